cmake_minimum_required(VERSION 3.8)
project(tube_modal_ros)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(diagnostic_msgs REQUIRED)
find_package(action_msgs REQUIRED)

file(GLOB _msgs RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} msg/*.msg)
file(GLOB _srvs RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} srv/*.srv)
file(GLOB _actions RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} action/*.action)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msgs}
  ${_srvs}
  ${_actions}
  DEPENDENCIES std_msgs builtin_interfaces diagnostic_msgs action_msgs
)

# rosidl already installs a Python package named tube_modal_ros (with msg/, srv/, action/);
# ament_python_install_package for the same name would clash, so install the sources plainly.
install(DIRECTORY tube_modal_ros
  DESTINATION ${PYTHON_INSTALL_DIR}
  PATTERN "__pycache__" EXCLUDE
  PATTERN "share" EXCLUDE)

install(DIRECTORY config launch msg srv action security DESTINATION share/${PROJECT_NAME})

# Node executables for `ros2 run tube_modal_ros <node>`.
file(GLOB _executables ${CMAKE_CURRENT_SOURCE_DIR}/scripts/*)
install(PROGRAMS ${_executables} DESTINATION lib/${PROJECT_NAME})

ament_package()
