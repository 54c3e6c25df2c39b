cmake_minimum_required(VERSION 3.8)
project(dmg_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Grasp.msg"
  "msg/InHandMotion.msg"
  "msg/PlanStats.msg"
  "srv/PlanInHand.srv"
  "srv/ManageGraphs.srv"
  "srv/CompleteShape.srv"
  "action/ExecutePlan.action"
  DEPENDENCIES geometry_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
