# DS-RNN for the TurtleBot 2i (issue 11): differential drive, the D435's 69.4 deg view, 5 humans
# (config/experiments/turtlebot.yaml). PPO settings as every shipped model (see fov90.yaml for why
# they differ from the paper's on this CPU).
#
# Stage 1 of a two-stage curriculum, to spend less than the reference's 20M unicycle steps:
# - warm start from the shipped holonomic DS-RNN FoV 90 model (models/dsrnn_fov90.pt): every
#   weight but the action head (init_skip), whose meaning changes from world [vx, vy] to [v, omega];
# - perfect sensing (the sensing model's identity setting).
# Stage 2 (turtlebot_noisy.yaml) continues from this run's best checkpoint with the fitted sensing
# model on.
experiment: turtlebot
network:
  kind: dsrnn
total_steps: 10000000
init_from: dsrnn_fov90.pt
init_skip: [actor_mean, log_std]
# --- tuned for this CPU ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
