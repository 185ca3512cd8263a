"""Robbit bringup: one YAML for every node, the stack launcher, the launch file for native ROS 2,
and the rosbag2-compatible MCAP recorder.
"""
