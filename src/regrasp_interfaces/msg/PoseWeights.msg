# One weight per pose of the PoseArray published with the same header (same stamp), e.g.
# the mass of each belief mode on /belief/hypothesis_weights (poses[0] = p1). Non-negative.
std_msgs/Header header
float64[] weights
