cmake_minimum_required(VERSION 3.16)
project(robbit_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

set(msg_files
  "msg/BrakeCommand.msg"
  "msg/BrakeEvent.msg"
  "msg/EncoderState.msg"
  "msg/GaitMetrics.msg"
  "msg/HwMotorCommand.msg"
  "msg/HwMotorFeedback.msg"
  "msg/HwServoCommand.msg"
  "msg/MotorCommand.msg"
  "msg/MotorState.msg"
  "msg/RobotState.msg"
)
# The services of simulation_interfaces and rosbag2_interfaces that carry data, field for field
# (neither package has a wheel here); payload-free services are std_srvs/Trigger.
set(srv_files
  "srv/Seek.srv"
  "srv/SetRate.srv"
  "srv/SetRobotState.srv"
  "srv/StepSimulation.srv"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
