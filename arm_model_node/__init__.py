"""Voluntary arm-support model of the patient (paper Sec. II-B): ROS-free core."""
