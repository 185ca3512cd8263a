# Brake request from brake_trigger to the servo link.
std_msgs/Header header

bool engage   # true: move the plate into the pin gap (lock the flywheel); false: release
