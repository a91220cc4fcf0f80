# One hand link that the joint-torque residuals flag as touching something.
# Detected from torques, never from the simulator's contact list.

uint8 SOURCE_UNKNOWN=0
uint8 SOURCE_OBJECT=1
# The table or anything that is not the object (the one piece of ground truth
# the robot is allowed, as in Zito et al. 2013).
uint8 SOURCE_ENVIRONMENT=2

string link_name
# Estimated contact point on the link surface, in header.frame_id of the array.
geometry_msgs/Point position
# Outward surface normal of the link at the contact point (unit), same frame.
geometry_msgs/Vector3 normal
# |measured torque - expected torque| of the joint that carries the link [N*m].
float64 torque_residual
# Contact force magnitude estimated from the residual and the lever arm [N].
float64 force_estimate
uint8 source
