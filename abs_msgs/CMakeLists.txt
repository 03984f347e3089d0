cmake_minimum_required(VERSION 3.16)
project(abs_msgs)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

set(msg_files
  "msg/WheelState.msg"
  "msg/RoadEstimate.msg"
  "msg/SlipReference.msg"
  "msg/BrakeCommand.msg"
  "msg/PlantState.msg"
  "msg/RunStatus.msg"
  "msg/SpeedEstimate.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES std_msgs builtin_interfaces
)

# The graph contract (topic names, QoS, stamp conversions) shared by every node, installed as a
# top-level Python module next to the generated abs_msgs package.
ament_python_install_package(abs_graph PACKAGE_DIR python/abs_graph)

# colcon test: test/ (abs_graph's unit tests and the flake8 / pep257 tests of the Python code)
# with pytest, under the repository's pytest.ini and root conftest.py (the rootdir found from the
# source folder). Nothing of test/ is installed.
if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(abs_msgs_pytest test TIMEOUT 300)
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
