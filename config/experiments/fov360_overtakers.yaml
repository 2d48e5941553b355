# FoV environment with the fast ORCA crowd of fov360_fast_humans.yaml (humans.preferred_speed v_pref,
# v_pref 0.5-2.0 m/s), one of whose 5 humans is an overtaker (our option humans.overtakers): it
# starts 2-5 m behind the robot's start near its line and walks past the robot's goal at 1.3-2.0
# m/s, ignoring the robot, as the recorded walkers who catch the robot from behind in hotel and
# zara2 (results/NOTES.md, issue 17). A training and test crowd for that failure, not the paper's.
scenario: fov
robot:
  kinematics: holonomic
  fov_deg: 360.0
humans:
  num_humans: 5
  preferred_speed: v_pref
  v_pref_range: [0.5, 2.0]
  overtakers: 1
