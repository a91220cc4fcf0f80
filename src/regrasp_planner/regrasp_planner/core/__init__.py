"""ROS-free core of regrasp_planner (numpy/scipy only; never imports rclpy or *_msgs)."""
