"""Device emulators on pseudo-terminals for hardware-in-the-loop runs without the hardware.

``epos2_emulator`` (maxon EPOS2, serial V1/V2) and ``arduino_emulator`` (the brake servo's
Arduino and its line protocol).  Both import the protocol code from ``robbit_control``, so
robbit_sim depends on robbit_control.  ROS-free: the sim-side nodes wire the hooks to hw/*.
"""
