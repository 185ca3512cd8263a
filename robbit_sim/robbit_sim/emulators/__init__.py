"""Device emulators on pseudo-terminals for hardware-in-the-loop runs without the hardware.

``epos2_emulator`` (maxon EPOS2, serial V1/V2) and ``arduino_emulator`` (the brake servo's
Arduino and its line protocol).  Both take the protocol code from ``robbit_protocols``, as the
drivers do; robbit_sim and robbit_control do not import each other.  ROS-free: the sim-side
nodes wire the hooks to hw/*.
"""
