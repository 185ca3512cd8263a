<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>robbit_bringup</name>
  <version>0.1.0</version>
  <description>Robbit bringup: one YAML for every node, the stack launcher, the launch file for native ROS 2, and the rosbag2-compatible MCAP recorder.</description>
  <maintainer email="robbit-maintainers@example.org">Robbit maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>  <!-- the monitor reads the nodes' counters -->
  <exec_depend>robbit_msgs</exec_depend>
  <exec_depend>robbit_common</exec_depend>
  <exec_depend>robbit_bag</exec_depend>
  <exec_depend>robbit_sim</exec_depend>
  <exec_depend>robbit_control</exec_depend>
  <exec_depend>robbit_analysis</exec_depend>  <!-- demo runs analyze -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
