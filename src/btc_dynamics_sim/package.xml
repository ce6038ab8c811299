<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>btc_dynamics_sim</name>
  <version>0.1.0</version>
  <description>Bidirectional-thrust quadrotor plant: singularity-free 6-DOF core with signed rotors and impulses, the closed-loop runner with snapshot/restore, and the sim node (/clock, lockstep).</description>
  <maintainer email="btc@example.org">BTC developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>btc_msgs</exec_depend>
  <exec_depend>px4_msgs</exec_depend>
  <exec_depend>btc_common</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
