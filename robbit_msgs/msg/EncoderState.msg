# Flywheel encoder, SI on the flywheel (output) side, relative to the body.
std_msgs/Header header

int64 counts        # raw encoder position [counts], motor side, as read from the controller
float64 position    # flywheel angle relative to the body [rad], flywheel side
float64 velocity    # flywheel angular velocity relative to the body [rad/s], flywheel side
