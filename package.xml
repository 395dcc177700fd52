<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>caustic_ros</name>
  <version>0.1.0</version>
  <description>Segments sunlight caustics in underwater camera images with an ONNX model and
    publishes a caustic mask (mono8, 255 = caustic) with each image: live on ROS 2 topics
    (caustic_mask_node) and offline, replaying recorded rosbag2, MCAP and ROS 1 bags into a
    new rosbag2 bag with MCAP storage (caustic-ros replay).</description>
  <maintainer email="caustic-ros@example.org">caustic_ros developers</maintainer>
  <license file="LICENSE">Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <!-- ROS packages imported by the node and the launch file. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>stereo_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- optional: caustic_odometry_node broadcasts odom -> camera where tf2_ros is there -->
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python libraries with system packages (rosdistro rosdep/python.yaml). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-psutil</exec_depend>

  <!-- Python libraries only on PyPI: rosdep installs these keys with pip. -->
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mcap (reading damaged MCAP files in replay) has no rosdep key that could be verified
       in rosdistro; install it yourself: pip install mcap==1.6.0 -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <!-- The tests also need onnx and mcap-ros2-support, no rosdep key verified for either:
       pip install onnx==1.19.1 mcap-ros2-support==0.6.0 -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
