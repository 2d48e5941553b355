"""Sim bridge: ``crowdsim_node`` runs CrowdSim and publishes what the robot's drivers would publish.

It will hold the node that steps the simulator on ``/cmd_vel`` and publishes the RealSense-like
RGB-D camera topics, T265-like odometry and, optionally, ground-truth humans, so that the whole
ROS graph (perception, localization, policy) runs without hardware.
"""
