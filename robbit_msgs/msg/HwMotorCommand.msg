# Raw motor controller command, device units (what crosses the wire to the EPOS2).
std_msgs/Header header

int32 current_ma   # motor current setpoint [mA], motor side
