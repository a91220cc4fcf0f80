"""pybullet world of regrasp: the simulated robot, object, table and depth camera."""
