cmake_minimum_required(VERSION 3.8)
project(franka_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
# The generated action types embed action_msgs/GoalInfo and unique_identifier_msgs/UUID.
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/GraspEpsilon.msg"
  "action/Grasp.action"
  "action/Homing.action"
  "action/Move.action"
  DEPENDENCIES action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
