<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>robbit_control</name>
  <version>0.1.0</version>
  <description>Robbit drivers: the motor-torque driver (EPOS2 current mode) and the servo-brake trigger running the momentum-stored-impulse cycle.</description>
  <maintainer email="robbit-maintainers@example.org">Robbit maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>robbit_msgs</exec_depend>
  <exec_depend>robbit_common</exec_depend>
  <exec_depend>robbit_protocols</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>  <!-- params.check_params_file -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
