<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>isac_tools</name>
  <version>0.1.0</version>
  <description>Command-line tools: ros2cli-style verbs (topic, service, node, param, bag, interface), sweeps and studies of missions on Dask, the Foxglove layout.</description>
  <maintainer email="dev@isac-ros2.example.org">isac-ros2 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>isac_common</exec_depend>
  <exec_depend>isac_planner</exec_depend>
  <exec_depend>uav_dynamics_sim</exec_depend>
  <exec_depend>isac_analysis</exec_depend>
  <exec_depend>isac_bringup</exec_depend>
  <exec_depend>rosidl_adapter</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
