<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>team_control</name>
  <version>0.1.0</version>
  <description>
    Optimal team control of UAVs inside a moving virtual ellipsoid (Dang et al. 2022,
    corrected), built on Kurzhanski's ellipsoidal framework: ellipsoid planner, per-UAV
    controllers, a kinematic simulator and a rosbag2 flight recorder.
  </description>
  <maintainer email="dev@team-control.local">team_control developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <!-- pip only (no rosdep keys): rosbags, daqp, clarabel, mujoco, dask, distributed,
       pyarrow (team-control sweep); see requirements.txt -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
