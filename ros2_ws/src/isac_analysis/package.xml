<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>isac_analysis</name>
  <version>0.1.0</version>
  <description>Analysis of recorded missions: bag I/O and provenance, metrics, the flight verdict, the paper's figures, animation, comparison, results table (no rclpy).</description>
  <maintainer email="dev@isac-ros2.example.org">isac-ros2 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>isac_common</exec_depend>
  <exec_depend>isac_beamformer</exec_depend>
  <exec_depend>isac_planner</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
