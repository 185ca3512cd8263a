<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>robbit_bag</name>
  <version>0.1.0</version>
  <description>Robbit bags, ROS-free: the rosbag2-convention MCAP writer of the recorder and the reader of the analysis (with salvage of truncated files), one package for both sides of the format as rosbag2_storage_mcap.</description>
  <maintainer email="robbit-maintainers@example.org">Robbit maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_index_python</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>rclpy</test_depend>
  <test_depend>robbit_msgs</test_depend>
  <test_depend>robbit_common</test_depend>  <!-- the pytest plugin and message fillers -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
