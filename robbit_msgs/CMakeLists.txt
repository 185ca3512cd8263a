cmake_minimum_required(VERSION 3.16)
project(robbit_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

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

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
