"""The robot-side logic of the ROS nodes, without ROS: pure Python and numpy, tested without rclpy.

The sim bridge's logic is :mod:`sim_bridge.episodes`; planar geometry is :mod:`crowdnav_dsrnn.frames`.

==================  ==========================================================================
module              concern
==================  ==========================================================================
``tracks``          track ids -> human slots (timeout, nearest-N), velocity from positions
``stamps``          message order per input stream: reorders dropped, clock jumps detected
``controller``      :class:`PolicyController`: policy + observation + safety + limits
``localization``    :class:`Localizer`: T265 odometry -> robot state in the navigation frame
==================  ==========================================================================
"""
