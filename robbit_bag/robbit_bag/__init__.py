"""Robbit bags, ROS-free: rosbag2-convention MCAP, ``writer`` (the recorder's) and ``reader``.

One package for both sides of the storage format, as rosbag2_storage_mcap holds both.
"""
