# Diagnostic run for issue 11 (not a deployment model): the TurtleBot experiment with a 360 deg
# view, perfect sensing. It asks how much of the TurtleBot's gap to the 0.90 goal is the camera's
# 69.4 deg view (side impacts from outside the view) and how much the body (0.7 m/s, no strafing,
# humans up to 1.5 m/s that ignore the robot). A 360 deg people detector (a lidar, as in the
# authors' later sim2real setup) is what such a model would need on the robot.
# Warm start: every weight of the stage-1 model (models/dsrnn_turtlebot_perfect.pt, 69.4 deg).
experiment: turtlebot
sensing: perfect
sim:
  robot.fov_deg: 360.0
network:
  kind: dsrnn
total_steps: 6000000
init_from: dsrnn_turtlebot_perfect.pt
init_skip: []
# --- tuned for this CPU (OMP_WAIT_POLICY=PASSIVE when two 1-thread runs share the 2 cores) ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
