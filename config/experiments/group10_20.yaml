# Group environment with the number of humans drawn from 10..20 per episode (our generalisation,
# possible because the networks mask padded human slots). Evaluate at group10/15/20.
scenario: group
robot:
  kinematics: holonomic
  fov_deg: 360.0
humans:
  num_humans: 20
  num_humans_range: [10, 20]
