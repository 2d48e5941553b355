# FoV 360 environment with a robot that may drive at up to 1.2 m/s (robot.v_pref; the paper's is
# 1.0 m/s): the smallest cap measured at which ORCA meets the held-out hotel goal of issue 17
# (results/levers/robot_v1.2/). Not the paper's robot; see fov360_robot_v1.5.yaml.
scenario: fov
robot:
  kinematics: holonomic
  fov_deg: 360.0
  v_pref: 1.2
humans:
  num_humans: 5
