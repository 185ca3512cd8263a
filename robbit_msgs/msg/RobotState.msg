# Ground truth of the simulated robot (planar, paper coordinates; REP 103 units).
# x forward, y up, phi counter-clockwise; phi = 0 with the CoM straight below the disc centre.
std_msgs/Header header

float64 x                    # CoM horizontal position [m]
float64 y                    # CoM height [m]
float64 phi                  # body angle [rad]
float64 x_dot                # CoM horizontal velocity [m/s]
float64 y_dot                # CoM vertical velocity [m/s]
float64 phi_dot              # body angular velocity [rad/s]
float64 flywheel_angle       # flywheel angle relative to the body [rad]
float64 flywheel_velocity    # flywheel angular velocity relative to the body [rad/s]
bool in_contact              # the disc touches the ground
float64 normal_impulse       # ground normal impulse of the last physics step [N*s]
float64 tangential_impulse   # ground friction impulse of the last physics step [N*s]
bool brake_locked            # the brake locks the flywheel to the body
float64 energy               # total mechanical energy, rest posture as zero of potential [J]
