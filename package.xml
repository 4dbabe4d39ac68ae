<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>silc_ros</name>
  <version>0.1.0</version>
  <description>
    Reference implementation of spatial iterative learning control (NO-SILC, HO-SILC, SILC-MPC)
    for micro-additive manufacturing, as a ROS 2 node graph that emulates an e-jet printer cell.
  </description>
  <maintainer email="silc-ros@example.org">silc_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-foxglove-sdk</exec_depend>
  <!-- the `afm` extra: real AFM files in and scan registration (imported only by the exchange backend) -->
  <exec_depend>python3-skimage</exec_depend>
  <exec_depend>python3-tifffile</exec_depend>
  <exec_depend>python3-gwyfile</exec_depend>
  <exec_depend>python3-igor2</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>python3-rosbags</test_depend>
  <test_depend>python3-mcap-ros2-support</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-protobuf</test_depend>
  <test_depend>python3-pil</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
