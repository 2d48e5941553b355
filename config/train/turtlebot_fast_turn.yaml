# Diagnostic run for issue 11: the TurtleBot experiment (69.4 deg camera, perfect sensing) with the
# Kobuki's full turning rate, max_angular_speed pi rad/s (data sheet: 180 deg/s) and
# max_angular_accel 2 pi rad/s^2 (0 -> pi rad/s in 0.5 s), instead of the experiment's safe 2.0 rad/s
# and 4.0 rad/s^2. It asks whether turning to look and to dodge faster buys success. If it does,
# the price on the robot is motion blur and the gyro above ~110 deg/s (REFERENCE.md).
# Warm start: every weight of the stage-1 model (models/dsrnn_turtlebot_perfect.pt); the action's
# omega scale changes from 2.0 to pi, so its turns start 57 % sharper.
experiment: turtlebot
sensing: perfect
sim:
  robot.max_angular_speed: 3.141592653589793
  robot.max_angular_accel: 6.283185307179586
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
