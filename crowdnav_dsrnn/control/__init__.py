"""The robot-side logic of the ROS nodes, without ROS: pure Python and numpy, tested without rclpy.

==================  ==========================================================================
module              concern
==================  ==========================================================================
``frames``          planar rigid-body helpers: yaw <-> quaternion, world <-> base velocities
``tracks``          track ids -> human slots (timeout, nearest-N), velocity from positions
``stamps``          message order per input stream: reorders dropped, clock jumps detected
``controller``      :class:`PolicyController`: policy + observation + safety + limits
``localization``    :class:`Localizer`: T265 odometry -> robot state in the navigation frame
``episodes``        CrowdSim episodes for the sim bridge: runner, metrics, lockstep stepping
==================  ==========================================================================
"""
