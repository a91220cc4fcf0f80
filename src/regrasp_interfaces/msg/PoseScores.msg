# Per-pose numbers parallel to the PoseArray published with the same header (same stamp),
# e.g. the fit scores on /perception/pose_sample_scores for /perception/pose_samples.
std_msgs/Header header
# One fit score per pose, in [0, 1] (higher is better).
float64[] scores
# One point-to-plane RMS residual of the fit's inliers per pose [m]; empty = unknown.
float64[] rms
