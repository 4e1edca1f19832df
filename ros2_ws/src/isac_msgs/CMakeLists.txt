cmake_minimum_required(VERSION 3.16)
project(isac_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Scenario.msg"
  "msg/SlotBeamforming.msg"
  "msg/BeamformingSchedule.msg"
  "msg/ControlProfile.msg"
  "msg/Waypoints.msg"
  "msg/PlannerStatus.msg"
  "msg/BeamPatternGain.msg"
  "msg/CommRates.msg"
  "msg/ControlInput.msg"
  "msg/FlightStatus.msg"
  "msg/DisturbanceEstimate.msg"
  "msg/UserReport.msg"
  "msg/UserReports.msg"
  "msg/UserPositions.msg"
  "msg/SensingTask.msg"
  "msg/SensingTasks.msg"
  "srv/SolveBeamforming.srv"
  "srv/AddSensingTask.srv"
  "srv/RemoveSensingTask.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
