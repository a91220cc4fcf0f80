"""Simulation core: pybullet and numpy only (no rclpy)."""
