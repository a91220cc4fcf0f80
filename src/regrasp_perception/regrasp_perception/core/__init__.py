"""ROS-free core of regrasp_perception (numpy/scipy only; never imports rclpy or *_msgs)."""
