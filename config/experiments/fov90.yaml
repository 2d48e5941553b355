# FoV environment (paper Sec. IV-A): 5 circle-crossing humans, robot FoV 90 deg, holonomic robot.
scenario: fov
robot:
  kinematics: holonomic
  fov_deg: 90.0
humans:
  num_humans: 5
