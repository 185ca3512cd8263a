# One brake engagement of the momentum-stored-impulse cycle (paper eqs 7-9).
std_msgs/Header header   # stamp: the time the brake was commanded

uint32 hop               # brake count since start (1 for the first brake)
float64 relative_speed   # flywheel speed relative to the body at the trigger [rad/s]
float64 impulse          # estimated transferred impulse dzeta = I_S*I_R/(I_S+I_R)*omega_rel [N*m*s]
float64 torque           # torque that charged the flywheel [N*m], flywheel side
float64 stance_time      # time from torque on to the brake command [s]
