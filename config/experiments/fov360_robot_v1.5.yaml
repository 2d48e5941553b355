# FoV 360 environment with a robot that may drive at up to 1.5 m/s (robot.v_pref; the paper's is
# 1.0 m/s), for the hotel question of issue 17: the recorded walkers who catch the robot from
# behind walk at 1.6-1.8 m/s. Not the paper's robot; used to measure what speed headroom buys
# (results/levers/robot_v1.5/).
scenario: fov
robot:
  kinematics: holonomic
  fov_deg: 360.0
  v_pref: 1.5
humans:
  num_humans: 5
