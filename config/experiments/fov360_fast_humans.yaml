# FoV environment with fast ORCA humans (our option humans.preferred_speed v_pref, v_pref 0.5-2.0 m/s):
# the ORCA crowd of config/train/real_mix_fast.yaml, to test models against walkers faster than the robot.
scenario: fov
robot:
  kinematics: holonomic
  fov_deg: 360.0
humans:
  num_humans: 5
  preferred_speed: v_pref
  v_pref_range: [0.5, 2.0]
