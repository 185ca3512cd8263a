<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>robbit_protocols</name>
  <version>0.1.0</version>
  <description>Robbit wire protocols, ROS-free and pure Python: the maxon EPOS2 serial framing, CRC, object dictionary and test vectors, and the brake servo line grammar. Used by the drivers (robbit_control) and the device emulators (robbit_sim).</description>
  <maintainer email="robbit-maintainers@example.org">Robbit maintainers</maintainer>
  <license>Apache-2.0</license>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
