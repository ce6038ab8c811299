cmake_minimum_required(VERSION 3.8)
project(px4_msgs)

# The PX4 uORB messages the BTC graph exchanges with a PX4 flight controller over uXRCE-DDS, field for
# field as in PX4 v1.16.0 (msg/ and msg/versioned/ of PX4-Autopilot, release/1.16). The package and type
# names are px4_msgs/msg/..., so the uXRCE-DDS agent's topics (/fmu/out/..., /fmu/in/...) match.
# A workspace that already builds PX4's own px4_msgs (release/1.16) must use that one instead of this.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorMotors.msg"
  "msg/OffboardControlMode.msg"
  "msg/VehicleCommand.msg"
  "msg/VehicleCommandAck.msg"
  "msg/VehicleOdometry.msg"
  "msg/VehicleStatus.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
