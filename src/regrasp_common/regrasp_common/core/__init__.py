"""ROS-free algorithms and models (numpy, scipy, trimesh, pybullet only; never rclpy)."""
