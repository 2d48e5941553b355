# FoV 360 deg with the reference code's unicycle robot, action (dv, dtheta) clipped to +-0.1 per step.
# The reference used dt = 0.1 s for its unicycle model.
scenario: fov
time_step: 0.1
robot:
  kinematics: unicycle
  fov_deg: 360.0
humans:
  num_humans: 5
