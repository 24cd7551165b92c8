cmake_minimum_required(VERSION 3.8)
project(reskill_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
# The generated action types embed action_msgs/GoalInfo and unique_identifier_msgs/UUID.
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/WorldState.msg"
  "msg/Belief.msg"
  "msg/SymbolicState.msg"
  "msg/FailureMode.msg"
  "msg/SkillEvent.msg"
  "msg/TrainingProgress.msg"
  "msg/ModelInfo.msg"
  "srv/ResetEpisode.srv"
  "srv/ClassifyFailure.srv"
  "srv/LoadModel.srv"
  "srv/DrawSkillGraph.srv"
  "action/ExecuteTask.action"
  "action/TrainRecoveries.action"
  DEPENDENCIES std_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
