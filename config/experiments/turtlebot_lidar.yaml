# TurtleBot 2i with a 2D lidar (issue 35): the body, reward and observation of turtlebot.yaml (read
# its header for every figure), seeing all around: the RPLIDAR A2 on the base plate at 0.25 m
# (the beam plane cuts people's legs), its people found by the lidar pipeline
# (perception.lidar_people: the leg detector models/lidar_people_rplidar_a2.json and the ground-plane
# tracker perception.people_tracker). The view is 360 deg; the sensing model fitted to that pipeline
# is config/sensing/rplidar_a2_fitted.yaml (`crowdnav perception-fit --sensor rplidar_a2`), given
# with --sensing lidar (perfect sensing by default, as every experiment).
# The camera still looks forward (camera_yaw 0); where it sees, its people join the same tracks on
# the robot, but the sensing model here is the lidar's alone.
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
  fov_deg: 360.0
  camera_yaw: 0.0
  goal_radius: 0.3
humans:
  num_humans: 5
reward:
  spin_penalty_factor: 0.8
