<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ipc_lmi</name>
  <version>0.1.0</version>
  <description>
    Balances an inverted pendulum on a wheeled mobile robot with a state-feedback gain designed
    by a Linear Matrix Inequality (cvxpy + Clarabel), on a pybullet-simulated robot: plant,
    controller, live gain service, recorder and offline analysis.
  </description>
  <maintainer email="ipc-lmi@example.com">ipc_lmi developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- launch/bringup.launch.py (ros2 launch); not on PyPI, so not needed to run the nodes. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- Not in rosdep's base keys: installed from PyPI by requirements.txt. -->
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <exec_depend>python3-clarabel-pip</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- The foxglove node's WebSocket server (ros2 run ipc_lmi foxglove). -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <!-- The recorder's crash recovery reads sqlite3 and MCAP chunks directly. -->
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-apsw-pip</exec_depend>
  <exec_depend>python3-backports-zstd-pip</exec_depend>

  <test_depend>builtin_interfaces</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
