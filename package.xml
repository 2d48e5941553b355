<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>crowdnav_dsrnn</name>
  <version>0.1.0</version>
  <description>
    Robot crowd navigation with the Decentralized Structural-RNN (DS-RNN, Liu et al., ICRA 2021):
    CrowdSim simulator, PPO training, baselines and evaluation protocol, RGB-D perception
    (YOLOv3 detector, SORT tracker), ROS 2 policy and localization nodes, and a sim bridge
    (installed as the ROS package sim_bridge from this same source tree).
  </description>
  <maintainer email="maintainers@crowdnav-dsrnn.org">crowdnav_dsrnn maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- policy_lifecycle_node serves the lifecycle services (rclpy.lifecycle). -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-skimage</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- torch, numba, filterpy and gymnasium have no reliable rosdep keys: pip installs them
       from requirements.txt (torch pinned to the CPU build). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
