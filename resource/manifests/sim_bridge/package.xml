<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- Installed as share/sim_bridge/package.xml so that ROS tools (ros2 pkg xml, share directory
     look-ups) see sim_bridge as a package. It is built and installed by the crowdnav_dsrnn
     package at the repository root; colcon never builds it on its own. -->
<package format="3">
  <name>sim_bridge</name>
  <version>0.1.0</version>
  <description>
    Runs CrowdSim and publishes what the robot's drivers would publish (RGB-D camera, odometry,
    optionally ground-truth humans) so the crowdnav_dsrnn ROS graph runs without hardware.
  </description>
  <maintainer email="maintainers@crowdnav-dsrnn.org">crowdnav_dsrnn maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>crowdnav_dsrnn</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
