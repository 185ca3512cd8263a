<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>robbit_common</name>
  <version>0.1.0</version>
  <description>Robbit shared node plumbing and the graph contract (like nav2_util / nav2_common): topic names, types, QoS and rates, parameter declaration, the one main(), polled reading, heartbeats, counted publishers, the shared setup() and the test helpers.</description>
  <maintainer email="robbit-maintainers@example.org">Robbit maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>  <!-- diagnostics: node counters on /diagnostics -->
  <exec_depend>robbit_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>  <!-- params.check_params_file -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
