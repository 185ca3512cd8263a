"""Robbit wire protocols, ROS-free: ``epos2`` (maxon EPOS2 serial) and ``servo_line`` (brake)."""
