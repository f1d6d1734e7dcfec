<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tube_modal_ros</name>
  <version>0.1.0</version>
  <description>Model, simulate, identify and tune the piezoelectric tube scanner of an atomic
    force microscope: shell and finite-element models, per-section frequency responses, modal
    actuation by constrained least squares, load balancing, as ROS 2 nodes.</description>
  <maintainer email="maintainers@tube-modal-ros.invalid">tube_modal_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>ament_cmake_python</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>diagnostic_msgs</depend>
  <depend>action_msgs</depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-qpsolvers-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- control, scikit-fem, numba (>= 0.60), gwyfile, nidaqmx (with its grpc extra), pyvisa and
       pyvisa-py (Debian's are older than pyproject.toml's minimum), daqp and cyclonedds have no rosdep
       keys, and Debian 12 and Ubuntu 22.04 ship numpy and scipy older than pyproject.toml's
       minimum: after rosdep, python3 -m pip install -r requirements.txt installs them all. -->

  <test_depend>python3-pytest</test_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
