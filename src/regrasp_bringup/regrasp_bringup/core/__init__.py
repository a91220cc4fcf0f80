"""ROS-free core of regrasp_bringup: the trial generator and the re-grasp loop's decisions and records."""
