<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gear_dyn_ros</name>
  <version>0.1.0</version>
  <description>
    Nonlinear torsional dynamics of a spiral bevel gear pair with backlash, time-varying mesh
    stiffness and transmission error: event-exact numba integrator, frequency sweeps,
    bifurcation analysis, and a real-time ROS 2 simulation node.
  </description>
  <maintainer email="maintainers@gear-dyn-ros.invalid">gear_dyn_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below checked against ros/rosdistro (jazzy/distribution.yaml,
       rosdep/python.yaml); test/test_packaging.py checks they cover what the code imports. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- xarray (gear_dyn_ros.load_result) has no rosdep key: pip, see setup.py -->
  <!-- dask and distributed (gear-dyn calibrate's executor) have no rosdep key in
       ros/rosdistro rosdep/python.yaml (checked 2026-08 snapshot): pip, see setup.py -->
  <!-- pip key; pulls mcap (and its zstd/lz4 codecs) -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
