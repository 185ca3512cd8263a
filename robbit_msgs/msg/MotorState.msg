# What motor_driver commands and what the motor controller reports, SI, flywheel side.
std_msgs/Header header

float64 torque_setpoint   # last valid torque setpoint received [N*m], flywheel side
float64 torque_applied    # torque actually commanded after limits and watchdog [N*m], flywheel side
float64 current           # motor current reported by the controller [A], motor side
bool enabled              # the driver is commanding the motor (false: zero current)
bool watchdog_tripped     # no setpoint within the watchdog timeout: current forced to zero
string fault              # empty when healthy; otherwise a short description of the fault
float64 cycle_rate        # achieved transport cycle rate [Hz] (0 when not measured)
