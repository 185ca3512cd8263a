"""maxon EPOS2 serial protocol (docs/hardware.md), pure: crc, framing, objects, vectors.

The host side (pyserial client, current-mode drive) is ``robbit_control.epos2``; the device side
is ``robbit_sim.emulators.epos2_emulator``; both build on these modules.
"""
