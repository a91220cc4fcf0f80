# Parameters of every regrasp node, in the ROS 2 params-file format.
# Loaded by `regrasp graph --params FILE` (default: this file) via --ros-args --params-file.
# The tactile observation model: ONE block for every node. The belief (likelihood) and the
# planner (expected contacts h of the IG cost) declare these obs_* parameters through
# regrasp_common.ros_params.declare_observation_model; other nodes ignore them. Each of the
# two publishes the model's digest in its status (key observation_digest) and the planner
# refuses to plan when the belief's digest differs (docs/sensing.md, "One observation model").
/**:
  ros__parameters:
    obs_eta: 1.0
    obs_lambda: 200.0
    obs_d_max: 0.04
    obs_floor: 0.001
    # Off: torque residuals are unsigned, a phalanx's back or tip contact reads like a pad's.
    obs_normal_test: false
    obs_normal_tolerance: 0.0
    # obs_links (observed links) is left at its default, derived from the robot model: every
    # phalanx, hand_palm, lbr_iiwa_link_7 and lbr_iiwa_link_6 (the arm's joint torques
    # localise contacts on the last three). List names here to observe fewer.
    obs_probes_per_link: 3
    obs_probe_error: 0.015
    # Faulty touch (docs/reliability.md): P(contact read | link not touching) and P(no contact
    # read | link touching), per link and reading; match the sim's contact_false_rate and
    # contact_missed_rate. Above obs_floor, a contact no particle comes near is read once as
    # a possible false contact (no re-seed); a second in a row re-seeds. Bundled: fn = 0.01
    # (8 clean miscalibrated trials: 8/8 vs 7/8 without it), fp = 0 (fp = fn = 0.01: 2/8).
    obs_false_positive: 0.0
    obs_false_negative: 0.01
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
    # Lockstep time: the sim steps only while it executes; these rates are per SIM second.
    camera_rate: 0.0        # depth frames while executing (0: one per set-up)
    joint_state_rate: 50.0
    clock_rate: 2.0         # each /clock wakes 4 nodes: raise it for a smoother RViz
    feedback_rate: 2.0      # ExecuteTrajectory feedback
    grasp_friction: 0.5
    # Injected touch faults per link and reading (guarded motion or closing), drawn from
    # (contact_fault_seed, the set-up's seed); 0 = none (docs/reliability.md).
    contact_false_rate: 0.0
    contact_missed_rate: 0.0
    contact_fault_seed: 0
    # Transient false contacts (spikes): onsets per link and second of a guarded motion, each
    # reporting its link for contact_spike_duration_s; 0 = none.
    contact_spike_rate: 0.0
    contact_spike_duration_s: 0.02
    # The guard stops once a residual has stayed over its threshold this long (0.008 s: two
    # 240 Hz steps); a spike shorter than it never stops a motion.
    guard_debounce_s: 0.008
    # A phalanx masked in a resumed approach (a suspected false contact) still stops the arm
    # when its joint's residual exceeds this [N m] (3x the contact threshold).
    masked_torque_bound: 0.5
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
    fit_fraction: 0.5
    references_per_fit: 8
    clusters_per_fit: 3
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
    # The orchestrator initialises through /belief/initialize with the trial's seed; from the
    # samples topic too, every trial drew a second belief it then replaced. A graph without an
    # orchestrator (your own pipeline) sets true.
    init_from_topic: false
    # N >= 500 as in the paper; 1000 fits the 50 ms update budget (docs/belief.md).
    num_particles: 1000
    # k = 5, the authors' implementation's value: the 5 heaviest mean-shift modes (p1 first),
    # topped up with draws when there are fewer (docs/belief.md).
    num_hypotheses: 5
    # Kernels from the fits' own within-cluster covariance (Silverman factor x kernel_scale)
    # plus floors in quadrature with each fit's excess rms; no hand-set width (docs/belief.md).
    kernel_scale: 1.0
    kernel_position_floor: 0.002
    kernel_rotation_floor: 0.02
    # A camera-extrinsic error biases every fit alike, so the fits cannot show it; 0 = the
    # fits alone. (The old fixed 4 cm kernel corresponds to about 0.04 here.)
    calibration_position_std: 0.0
    mode_position_bandwidth: 0.015
    mode_rotation_bandwidth: 0.25
    mode_min_mass: 0.01
    use_no_contact_evidence: true
    use_swept_path: true
    swept_margin: 0.005
    swept_log_penalty: -20.0
    resample_threshold: 0.5
    roughening_position_std: 0.003
    roughening_rotation_std: 0.02
    # Objects stand upright on the table (z = 0): particles keep their yaw only (docs/belief.md).
    rest_on_table: true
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
    object_margin: 0.005
    resolution: 0.03
    cost_resolution: 0.4
    limit_fraction: 0.1
    lazy_iterations: 200
    # Entry choice, chance constraint, J-bar form, first contacts (docs/planner.md)
    entry_choice: true
    entry_yaw_step: 1.5708
    collision_check: belief
    collision_mass: 0.25
    cage_radius: 0.06
    jbar_variant: paper
    ig_feature: contact
    ig_reach: 0.1
    ig_scale: 10.0
    contact_h: 0.5
    # strategy regrasp_lookahead (docs/planner.md, "Lookahead"): truths M, posterior support, route variants
    lookahead_truths: 16
    lookahead_particles: 256
    lookahead_variants: regrasp,regrasp_ig
orchestrator:
  ros__parameters:
    use_sim_time: true
    strategy: regrasp_ig
    max_iterations: 10
    # Success = force closure and epsilon >= epsilon_min_fraction x the nominal epsilon of the
    # same grasp executed at the true pose (the sim computes it on every set-up).
    epsilon_min_fraction: 0.5
    object: mug
    # Trial regime of a goal that names none (regrasp_common/core/trials.py REGIMES; docs/experiment.md). The
    # regime sets the generator's ranges; object_x_range, object_y_range, object_yaw_range,
    # depth_noise_std, induced_error_range and camera_rotation_range_deg replace the regime's
    # value only when set here (their default, NaN, means "the regime's"). Default
    # miscalibrated_stated: a 4-7 cm camera error whose stated accuracy (4 cm) the belief is
    # told, so the initial belief errs by the paper's 4-7 cm and still holds the truth
    # (docs/belief.md, "Regimes with a stated calibration accuracy").
    regime: miscalibrated_stated
    num_fits: 50
    record_particles: 100
    plan_time_budget: 10.0
    timeout_setup: 120.0
    timeout_sense: 60.0
    timeout_belief: 30.0
    timeout_motion: 300.0
    timeout_connect: 30.0
    retreat_lift: 0.0
    # Graded contact: an object contact at or after the plan's entry_time (its final
    # guarded entry into the caging pre-grasp) updates the belief, then the hand closes from there
    # instead of re-planning. A plan with entry_time 0 (not known) re-plans on every contact.
    graded_contact: true
    # An object contact on the approach before entry_time: withdraw (open the hand, retreat, a new
    # attempt) or replan_from_contact (update the belief, back the palm off contact_backoff [m]
    # along the executed path, plan again from there, in the same attempt; at most
    # max_replans_per_attempt times, then withdraw). docs/orchestrator.md, "Re-plan from the contact".
    on_contact: withdraw
    max_replans_per_attempt: 2
    contact_backoff: 0.05
    # An approach stop on phalanges whose belief-weighted contact probability (sum of w x h, the
    # belief's probe before its update) is below suspect_h on every link is a suspected false
    # contact: update the belief with it, resume the same approach with those links masked (the
    # same attempt), at most max_resumes times per approach; 0 = off (docs/reliability.md).
    suspect_h: 0.005
    max_resumes: 3
