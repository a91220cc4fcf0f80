# Parameters of every regrasp node, in the ROS 2 params-file format.
# Loaded by `regrasp graph --params FILE` (default: this file) via --ros-args --params-file.
sim:
  ros__parameters:
    object: mug
    object_x: 0.6
    object_y: 0.0
    object_yaw: 0.0
    free_object: false
    depth_noise_std: 0.001
    seed: 0
    hand_torque_threshold: 0.15
    grasp_effort: 1.5
    camera_rate: 1.0
    joint_state_rate: 50.0
    idle_real_time_factor: 1.0
    grasp_friction: 0.5
perception:
  ros__parameters:
    use_sim_time: true
belief:
  ros__parameters:
    use_sim_time: true
planner:
  ros__parameters:
    use_sim_time: true
