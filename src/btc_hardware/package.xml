<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>btc_hardware</name>
  <version>0.1.0</version>
  <description>Hardware interfaces of BTC: motion-capture odometry node and the MAVLink bridge toward a flight controller or reversible ESC board.</description>
  <maintainer email="btc@example.org">BTC developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>btc_msgs</exec_depend>
  <exec_depend>btc_common</exec_depend>
  <exec_depend>btc_controller</exec_depend>  <!-- px4_bridge refuses odometry by the controller's own quaternion tolerance -->
  <exec_depend>px4_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
