"""Perception for the TurtleBot 2i experiment: people detection and tracking from RGB-D images.

It will hold the OpenCV DNN YOLOv3 person detector, the SORT tracker (filterpy Kalman filter
plus appearance matching), the fusion of boxes with the aligned depth image into 2D human
positions, and the detector/tracker node that publishes tracked humans with their ids.
"""
