"""The graph's contract: topic names, QoS, and the only core <-> ROS message conversion.

``topics`` has no ROS imports at module level; ``qos`` and ``convert`` import rclpy / message
packages.
"""
