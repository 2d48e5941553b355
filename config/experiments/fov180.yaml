# FoV environment (paper Sec. IV-A): 5 circle-crossing humans, robot FoV 180 deg, holonomic robot.
scenario: fov
robot:
  kinematics: holonomic
  fov_deg: 180.0
humans:
  num_humans: 5
