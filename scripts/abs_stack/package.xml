<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>abs_stack</name>
  <version>0.1.0</version>
  <description>Orchestration of the ABS graph: run_stack (start, wire, supervise, summarise), the
    MCAP recorder, replay and re-simulation of recorded runs, run summaries and figures, and the
    one-process loop the benchmarks use.</description>
  <maintainer email="maintainers@users.noreply.github.com">ABS stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the graph: message types, the graph description, and the nodes it starts -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>abs_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>abs_plant</exec_depend>
  <exec_depend>abs_estimator</exec_depend>
  <exec_depend>abs_mapping</exec_depend>
  <exec_depend>abs_controller</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- bags: rosbags and mcap come from PyPI (requirements.txt pins them) -->
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-mcap</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-mcap-ros2-support</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>rcl_interfaces</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
