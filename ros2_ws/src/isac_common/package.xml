<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>isac_common</name>
  <version>0.1.0</version>
  <description>The mission contract every isac-ros2 package shares: scenario and its loader (with the shipped scenario files), vehicle parameters, the sim-time convention, topic/service names with their QoS, units (dBm/W), the optional-numba switch and the node runtime.</description>
  <maintainer email="dev@isac-ros2.example.org">isac-ros2 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>isac_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
