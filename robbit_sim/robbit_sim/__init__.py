"""Physics simulation of Robbit (off-centred disc with flywheel and servo brake), the sim node
that stands in for the hardware, the motion-capture pose source and serial device emulators.
"""
