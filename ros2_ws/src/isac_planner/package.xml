<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>isac_planner</name>
  <version>0.1.0</version>
  <description>Control-parametrised trajectory optimisation (P1 3-DoF, P2 6-DoF) with the exact penalty method, Algorithm 1 and the P0 benchmark; the planner node.</description>
  <maintainer email="dev@isac-ros2.example.org">isac-ros2 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>isac_common</exec_depend>
  <exec_depend>isac_msgs</exec_depend>
  <exec_depend>uav_dynamics_sim</exec_depend>
  <exec_depend>isac_beamformer</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
