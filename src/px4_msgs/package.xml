<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>px4_msgs</name>
  <version>1.16.0</version>
  <description>The PX4 v1.16.0 uORB messages BTC exchanges with a PX4 flight controller through the uXRCE-DDS agent (VehicleOdometry, ActuatorMotors, OffboardControlMode, VehicleCommand, VehicleCommandAck, VehicleStatus), field for field as in PX4-Autopilot release/1.16, under the px4_msgs package name.</description>
  <maintainer email="btc@example.org">BTC developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
