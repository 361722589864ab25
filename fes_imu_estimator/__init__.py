"""IMU-based joint-angle estimator: complementary filter core (estimator.py), node loop (core.py), ROS shell (node.py)."""
