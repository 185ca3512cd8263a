"""Robbit drivers: the motor-torque driver (EPOS2 current mode) and the servo-brake trigger
running the momentum-stored-impulse cycle.
"""
