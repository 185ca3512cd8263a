# Raw motor controller feedback, device units, motor side (EPOS2 objects 0x6064, 0x6069/0x2028, 0x6078, 0x6041).
std_msgs/Header header

int64 position_counts   # motor position [counts] (quadrature counts, relative to the body)
int32 velocity_rpm      # averaged motor velocity [rpm], motor side
int32 current_ma        # averaged motor current [mA]
uint16 statusword       # CiA 402 statusword
