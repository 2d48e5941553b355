# TurtleBot 2i deployment experiment (issue 11): the paper's FoV environment (5 circle-crossing
# ORCA humans that ignore the robot) with the robot's own body and camera.
#
# Body: a Kobuki differential-drive base. The action is normalised, [-1, 1]^2 spanning
# [min_speed, v_pref] x [-max_angular_speed, max_angular_speed] (0 = half speed, straight on),
# then acceleration-limited: crowdnav_dsrnn.sim.kernels.diff_drive_command, the same function the
# policy node applies (config/turtlebot.yaml gives the node the same limits).
# - v_pref 0.7 m/s: the Kobuki's rated top speed (Kobuki data sheet: 70 cm/s).
# - min_speed 0: no driving backwards (the camera looks forward); the reference's backward
#   penalty stays in the reward but never fires.
# - max_angular_speed 2.0 rad/s: the Kobuki rates 180 deg/s (pi rad/s); 2.0 keeps ~35 % margin
#   for the acceleration limiter, the load of the 2i's mast, and motion blur in the camera.
# - max_linear_accel 1.0 m/s^2, max_angular_accel 4.0 rad/s^2: 0 -> 0.7 m/s in 0.7 s, 0 -> 2 rad/s
#   in 0.5 s (the per-step changes at dt 0.25 are 0.25 m/s and 1.0 rad/s).
# - radius 0.18 m: the Kobuki base is 354 mm across; the 2i's plates and mast stay inside it.
# - goal_radius 0.3 m: success within 0.3 m of the goal, the same distance as in every paper
#   experiment (there it is the 0.3 m robot radius); the reference rule (the robot's own radius)
#   would ask the small Kobuki for 0.18 m. The policy node stops at goal_tolerance (0.6 m on the
#   paper's robot, config/turtlebot.yaml).
# Camera: a RealSense D435 colour stream, 69.4 deg horizontal FoV, facing forward (camera_yaw 0).
# The sensing model (detection by range and occlusion, noise, track delays, latency) is the
# `sensing:` block; perfect here, the noisy variant is turtlebot_noisy.yaml (fitted parameters).
# Reward: the paper's, plus the reference's unicycle terms. The spin penalty is -factor * dtheta^2
# per step; the reference used factor 2 at dt 0.1 s, and 0.8 at dt 0.25 s gives the same cost per
# second of turning at a given omega (2 * w^2 * 0.1^2 / 0.1 = 0.8 * w^2 * 0.25^2 / 0.25).
# Observation: in the robot's frame (observation_frame: robot, our option; the paper's experiments
# keep the world frame). A diff-drive policy then needs no rotation by its heading, and on the
# robot no global position: odometry drift does not change what it sees.
scenario: fov
time_step: 0.25
observation_frame: robot
robot:
  kinematics: diff_drive
  radius: 0.18
  v_pref: 0.7
  min_speed: 0.0
  max_angular_speed: 2.0
  max_linear_accel: 1.0
  max_angular_accel: 4.0
  fov_deg: 69.4
  camera_yaw: 0.0
  goal_radius: 0.3
humans:
  num_humans: 5
reward:
  spin_penalty_factor: 0.8
