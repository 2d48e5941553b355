"""Perception for the TurtleBot 2i experiment: people detection and tracking from RGB-D images.

Library (no rclpy; tested without ROS), one concept per module:

- ``detector``: YOLO person detector on OpenCV DNN (Darknet cfg/weights, size-checked by
  ``darknet``; or ONNX); ``fetch_weights`` caches the real yolov3-tiny.
- ``detection``, ``kalman_filter``, ``track``, ``matching``, ``appearance``, ``tracker``: SORT
  with filterpy's Kalman filter (dt from stamps) and Deep SORT's appearance cascade (HSV
  histograms or the detector's CNN features).
- ``camera`` (intrinsics, mounting, planar pose) and ``depth_fusion``: boxes + aligned depth ->
  positions in the navigation frame.
- ``pipeline`` (detect + track + fuse per frame, configured by ``config.PerceptionConfig``) and
  ``annotate`` (the debugging image).
- ``time_sync``: colour/depth pairing by stamp and the robot pose at a stamp.

ROS side: ``messages`` (message <-> numpy conversions, message types only) and
``perception_node`` (``ros2 run crowdnav_dsrnn perception_node``), which publishes the tracked
humans with their track ids. Topic names, QoS and stamp conversions are
:mod:`crowdnav_dsrnn.ros_interface`'s; the synthetic RGB-D camera is :mod:`sim_bridge.synthetic_camera`.
"""
