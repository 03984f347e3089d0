<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>abs_estimator</name>
  <version>0.1.0</version>
  <description>Road-parameter (theta) observer node: estimates the LuGre road parameter from the wheel speed and the brake input.</description>
  <maintainer email="maintainers@users.noreply.github.com">ABS stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>abs_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <!-- the tyre and vehicle model (abs_plant.tire, abs_plant.quarter_car) is the plant's: the observer uses the same equations and parameter set, so it stays there, and the observer depends on it -->
  <exec_depend>abs_plant</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
