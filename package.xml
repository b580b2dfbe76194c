<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>aerostate_ros</name>
  <!-- Keep in step with __version__ in aerostate_ros/__init__.py
       (test/test_package_build.py checks this). -->
  <version>0.1.0</version>
  <description>
    Real-time unsteady aerodynamic state estimation at high angle of attack:
    the Goman-Khrabrov (1994) state-space model, an extended Kalman filter for
    the flow-separation variable, and a ROS 2 node around them.
  </description>
  <maintainer email="maintainers@aerostate.invalid">aerostate_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 packages the code imports (rclpy, the interface packages of the
       topics and parameters, rosidl_parser for the CDR walk); std_msgs also for
       the .msg text of std_msgs/Header in the bag schemas. -->
  <exec_depend>rclpy</exec_depend>
  <!-- launch/estimator.launch.py -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <!-- Python libraries with system-package rosdep keys (rosdep/python.yaml). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <!-- PyPI-only libraries, rosdep pip keys (rosdep/python.yaml); under PEP 668
       (Ubuntu Noble) `rosdep install` needs PIP_BREAK_SYSTEM_PACKAGES=1 for them.
       python3-filterpy-pip -> filterpy.
       mcap-ros2-support -> mcap-ros2-support, which pulls in mcap, and mcap
       pulls in zstandard and lz4: ros/rosdistro has no key for mcap or for
       zstandard (both imported by aerostate_ros.bag.mcap_io), so this is the key
       that installs them. The tests' own use of mcap_ros2 is covered by it
       (a test_depend repeating an exec_depend is an error for catkin_pkg). -->
  <exec_depend>python3-filterpy-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- jsbsim (PyPI "jsbsim") has no rosdep key; it is only needed by the
       JSBSim-driven simulation and is installed from requirements.txt.
       Install it with `pip install jsbsim` on a system built with rosdep.
       dask and distributed (the replay campaigns over several bags) have no
       rosdep key either: `pip install dask distributed` (Ubuntu: python3-dask,
       python3-distributed). -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
