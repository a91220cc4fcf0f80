cmake_minimum_required(VERSION 3.16)
project(regrasp_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Contact.msg"
  "msg/ContactArray.msg"
  "msg/GraspQuality.msg"
  "msg/PoseWeights.msg"
  "msg/PoseScores.msg"
  "srv/SetupTrial.srv"
  "srv/SamplePoses.srv"
  "srv/UpdateBelief.srv"
  "srv/InitBelief.srv"
  "srv/PlanRetreat.srv"
  "action/ExecuteTrajectory.action"
  "action/CloseHand.action"
  "action/PlanGrasp.action"
  "action/RunTrial.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
