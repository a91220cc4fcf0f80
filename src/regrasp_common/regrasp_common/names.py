"""Every topic, service, action, frame and node name of the regrasp graph
(docs/architecture.md, "Nodes and names").

The one module that owns names: nodes, tests and tools import them from here.
"""

from typing import Final

# Frames.
WORLD_FRAME: Final = "world"
CAMERA_OPTICAL_FRAME: Final = "camera_depth_optical_frame"

# Node names (each node runs in its own process).
SIM_NODE: Final = "sim"
PERCEPTION_NODE: Final = "perception"
BELIEF_NODE: Final = "belief"
PLANNER_NODE: Final = "planner"
ORCHESTRATOR_NODE: Final = "orchestrator"

# Topics.
ROBOT_DESCRIPTION: Final = "/robot_description"
CLOCK: Final = "/clock"
JOINT_STATES: Final = "/joint_states"
DEPTH_IMAGE: Final = "/camera/depth/image_raw"
DEPTH_CAMERA_INFO: Final = "/camera/depth/camera_info"
DEPTH_POINTS: Final = "/camera/depth/points"
HAND_CONTACTS: Final = "/hand/contacts"
POSE_SAMPLES: Final = "/perception/pose_samples"
POSE_SAMPLE_SCORES: Final = "/perception/pose_sample_scores"
"""regrasp_interfaces/msg/PoseScores parallel to POSE_SAMPLES (one score and rms per pose), latched,
with the same header stamp as the PoseArray it belongs to (subscribers pair them by stamp)."""
BELIEF_PARTICLES: Final = "/belief/particles"
BELIEF_HYPOTHESES: Final = "/belief/hypotheses"
BELIEF_HYPOTHESIS_WEIGHTS: Final = "/belief/hypothesis_weights"
"""regrasp_interfaces/msg/PoseWeights parallel to BELIEF_HYPOTHESES (each mode's mass), latched."""
BELIEF_ESTIMATE: Final = "/belief/estimate"
PLANNER_TRAJECTORY: Final = "/planner/trajectory"
JOINT_TRAJECTORY: Final = "/arm_hand_controller/joint_trajectory"
BELIEF_MARKERS: Final = "/belief/markers"
"""visualization_msgs/MarkerArray of the belief (ns ``belief``), latched (TRANSIENT_LOCAL): the
latest belief for a viewer that starts late. Each array starts with a DELETEALL."""
PLANNER_MARKERS: Final = "/planner/markers"
"""visualization_msgs/MarkerArray of the latest plan (ns ``planner``), latched like
PLANNER_TRAJECTORY. Each array starts with a DELETEALL."""
DIAGNOSTICS: Final = "/diagnostics"
GROUND_TRUTH_OBJECT_POSE: Final = "/sim/ground_truth/object_pose"

# Actions.
EXECUTE_TRAJECTORY: Final = "/arm_hand_controller/execute_trajectory"
CLOSE_HAND: Final = "/hand_controller/close_hand"

PLAN_GRASP: Final = "/planner/plan_grasp"
RUN_TRIAL: Final = "/orchestrator/run_trial"

# Services.
SIM_SETUP_TRIAL: Final = "/sim/setup_trial"
SIM_RESET_ROBOT: Final = "/sim/reset_robot"
PERCEPTION_SAMPLE: Final = "/perception/sample"
"""regrasp_interfaces/srv/SamplePoses."""
BELIEF_INIT: Final = "/belief/initialize"
"""regrasp_interfaces/srv/InitBelief."""
BELIEF_UPDATE: Final = "/belief/update"
"""regrasp_interfaces/srv/UpdateBelief."""
BELIEF_RESET: Final = "/belief/reset"
"""std_srvs/srv/Trigger: forget the belief (uninitialised until the next samples)."""
PLAN_RETREAT: Final = "/planner/plan_retreat"
"""regrasp_interfaces/srv/PlanRetreat."""


def status_topic(node_name: str) -> str:
    """Each node's own DiagnosticArray status topic, ``/<node>/status``."""
    return f"/{node_name}/status"
