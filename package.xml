<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pmsm_control</name>
  <version>0.1.0</version>
  <description>
    Speed control of permanent-magnet synchronous motors: backstepping nonsingular
    terminal sliding mode control with a finite-time disturbance observer
    (BNTSMC+FTDO), a CAN drive bridge, a simulated inverter, MCAP recording and
    the paper's controller comparison.
  </description>
  <maintainer email="pmsm_control@example.com">pmsm_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key resolves on ROS 2 Jazzy (checked by test/test_dependencies.py against the
       rosdistro key list). Python packages without a key (Dask distributed and cma for
       `tune`, python-can-remote for the tests and the development CAN transport) are in
       requirements.in; README "Dependencies" says how to install them. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
