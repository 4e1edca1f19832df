<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>isac_live</name>
  <version>0.1.0</version>
  <description>Live view: the running mission graph served to Foxglove over WebSocket (foxglove-sdk).</description>
  <maintainer email="dev@isac-ros2.example.org">isac-ros2 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>isac_common</exec_depend>
  <exec_depend>isac_msgs</exec_depend>
  <exec_depend>isac_analysis</exec_depend>
  <exec_depend>isac_bringup</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
