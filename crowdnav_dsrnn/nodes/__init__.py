"""The ROS 2 nodes of crowdnav_dsrnn, one class per module (the sim bridge's is ``sim_bridge.crowdsim_node``).

=========================  ================================================================
``policy_node``            robot state + tracked humans + goal -> /cmd_vel (DS-RNN or a baseline)
``policy_lifecycle_node``  the same as a managed (lifecycle) node
``localization_node``      T265 odometry -> robot state in the re-zeroed navigation frame
=========================  ================================================================

Topics and message conventions: :mod:`crowdnav_dsrnn.ros_interface`; QoS profiles: ``qos``. The logic lives in
:mod:`crowdnav_dsrnn.control` and is tested without ROS.
"""
