<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mrf_occupancy_ros</name>
  <version>0.1.0</version>
  <description>
    Online 2-D occupancy grid mapping from laser scans and known poses, denoised with the
    linear filter derived from a Markov random field prior (Li, Barao, Rato: "Online
    learning occupancy grid maps for mobile robots").
  </description>
  <maintainer email="maintainers@mrf-occupancy-ros.invalid">mrf_occupancy_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <!-- launch/mrf_mapper.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mrf_replay, mrf_bench and the figures (the node never imports them) -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- mrf_bench's Foxglove client (item 4's viewer), and the tests' -->
  <exec_depend>python3-websockets</exec_depend>
  <!-- The live view in Foxglove (the foxglove_port parameter, mrf_replay's foxglove option) is optional and has
       no rosdep key: pip install foxglove-sdk, or mrf_occupancy_ros[foxglove]. -->
  <!-- mrf_replay's jobs and scheduler options map bags on Dask distributed (cluster.py);
       neither dask nor distributed has a rosdep key in ros/rosdistro (not even a -pip one):
       pip install dask distributed (versions: constraints.txt). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pil</test_depend>
  <!-- The tests also read .mcap files with the mcap library (and its zstandard); neither
       has a rosdep key in ros/rosdistro: pip install mcap. mrf_bench compares with OctoMap
       through octomap-python when it is installed (no rosdep key either; make bench installs it). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
