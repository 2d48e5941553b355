# Group environment (paper Sec. IV-A): 10 humans, static circle groups plus <= 4 crossers, FoV 360 deg.
scenario: group
robot:
  kinematics: holonomic
  fov_deg: 360.0
humans:
  num_humans: 10
