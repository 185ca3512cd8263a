# Raw servo command, device units (what the Arduino turns into a servo pulse).
std_msgs/Header header

uint16 pulse_us   # servo pulse width [us]; the brake's release and engage widths are parameters
