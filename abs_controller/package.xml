<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>abs_controller</name>
  <version>0.1.0</version>
  <description>Direct adaptive fuzzy (DAFC) slip controller node, plain and lifecycle variants.</description>
  <maintainer email="maintainers@users.noreply.github.com">ABS stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <!-- model-free: no dependency on abs_plant (the controller plugs into other vehicle stacks) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>abs_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-yaml</test_depend>
  <test_depend>lifecycle_msgs</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
