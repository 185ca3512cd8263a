# Torque setpoint for the flywheel motor, SI, on the flywheel (output) side of the gear.
# Published by brake_trigger on motor/torque_setpoint; consumed by motor_driver.
std_msgs/Header header

float64 torque   # torque of the motor on the flywheel [N*m], flywheel side (reaction -torque on the body); positive spins the flywheel up in +phi and rolls the body forward
