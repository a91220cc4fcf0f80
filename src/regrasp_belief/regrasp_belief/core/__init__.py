"""ROS-free core of regrasp_belief (numpy/scipy only; never imports rclpy or *_msgs)."""
