# Ablation: full 6-D belief (rest_on_table off, as in session 2's study); otherwise the bundled defaults (commit b32f381).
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
    object: mug
    # Believed camera extrinsic (optical frame in world) = the sim's true mount;
    # the orchestrator perturbs it per trial (set_parameters) to simulate miscalibration.
    camera_xyz: [1.25, 0.45, 0.6]
    camera_quat_xyzw: [0.4113424849960582, 0.7850752399900333, -0.41019733905736855, -0.21492410433014128]
    num_fits: 50
    cloud_wait_timeout: 5.0
    voxel_size: 0.006
    angle_bins: 15
    max_bucket: 48
    num_references: 120
    references_per_fit: 20
    clusters_per_fit: 2
    upright_prior: true
    max_tilt_deg: 25.0
    workspace_min: [0.0, -0.8, -0.15]
    workspace_max: [1.3, 0.8, 0.5]
    plane_threshold: 0.004
    min_height: 0.007
    cluster_radius: 0.012
    icp_iterations: 20
    icp_max_distance: 0.015
    inlier_threshold: 0.004
belief:
  ros__parameters:
    use_sim_time: true
    object: mug
    seed: 0
    # N >= 500 as in the paper; 1000 fits the 50 ms update budget (docs/belief.md).
    num_particles: 1000
    # k = 5, the authors' implementation's value (p1 = mode + 4 drawn).
    num_hypotheses: 5
    kernel_position_std: 0.02
    kernel_rotation_std: 0.05
    obs_eta: 1.0
    obs_lambda: 200.0
    obs_d_max: 0.04
    obs_floor: 0.001
    obs_normal_test: false
    use_no_contact_evidence: true
    use_swept_path: true
    swept_margin: 0.005
    swept_log_penalty: -20.0
    resample_threshold: 0.5
    roughening_position_std: 0.003
    roughening_rotation_std: 0.02
    # Objects stand upright on the table (z = 0): particles keep their yaw only (docs/belief.md).
    rest_on_table: false
    table_height: 0.0
    degeneracy_log_likelihood: -12.0
planner:
  ros__parameters:
    use_sim_time: true
    object: mug
    alpha: 1.0
    beta: 1.0
    gamma: 0.2
    zeta: 0.5
    rho: 0.1
    r_l: 0.25
    r_a: 0.5
    r: 1.2
    k: 5
    arm_nodes: 1000
    goal_region_nodes: 400
    goal_region_sigma: 0.25
    informative_sigma: 0.04
    k_nearest: 20
    tube_nodes: 250
    tube_radius: 0.12
    tube_hand_sigma: 0.15
    smoothing_iterations: 60
    final_descent: 0.03
    time_budget: 5.0
    seed: 0
    mahalanobis_factor: 0.01
    lift_height: 0.2
    speed_scale: 0.5
    table_margin: 0.01
    object_margin: 0.0
    resolution: 0.03
    cost_resolution: 0.2
    limit_fraction: 0.1
    lazy_iterations: 200
orchestrator:
  ros__parameters:
    use_sim_time: true
    strategy: regrasp_ig
    max_iterations: 10
    # Success = force closure and epsilon >= epsilon_min_fraction x the nominal epsilon of the
    # same grasp executed at the true pose (the sim computes it on every set-up).
    epsilon_min_fraction: 0.5
    object: mug
    object_x_range: [0.55, 0.65]
    object_y_range: [-0.08, 0.08]
    object_yaw_range: [-3.141592653589793, 3.141592653589793]
    depth_noise_std: 0.001
    # The camera miscalibration perception is given makes the object's estimate err by this much [m]
    # (DESIGN.md §5: the regime of the paper's Table I, 4-7 cm).
    induced_error_range: [0.04, 0.07]
    camera_rotation_range_deg: [0.5, 2.0]
    num_fits: 50
    record_particles: 200
    plan_time_budget: 10.0
    timeout_setup: 120.0
    timeout_sense: 60.0
    timeout_belief: 30.0
    timeout_motion: 300.0
    timeout_connect: 30.0
    retreat_lift: 0.0
