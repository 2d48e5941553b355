"""Sim bridge: ``crowdsim_node`` runs CrowdSim and publishes what the robot's drivers would publish.

====================  ========================================================================
module                concern
====================  ========================================================================
``episodes``          CrowdSim episodes without ROS: runner (the evaluation's metrics), stepping
``messages``          sim frame -> T265-like odometry, goal, ground-truth humans, scene markers
``synthetic_camera``  a D435-like RGB-D render of the simulator's humans
``crowdsim_node``     the node: steps the simulator on ``cmd_vel`` and publishes the above
====================  ========================================================================

With it the whole ROS graph (perception, localization, policy) runs without hardware.
"""
