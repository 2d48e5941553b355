# DS-RNN for the TurtleBot 2i, stage 2 of the curriculum (issue 11): the shipped deployment model.
# Continues from stage 1 (config/train/turtlebot.yaml: warm start from the holonomic FoV 90 model,
# perfect sensing) with the sensing model fitted to perception_node on
# (`crowdnav perception-fit` -> config/sensing/d435_fitted.yaml): detection by range and occlusion,
# position noise, confirmation delay, track loss, identity switches, false positives, latency.
# Every weight comes from stage 1's checkpoint (init_skip empty); the optimizer starts fresh.
experiment: turtlebot
sensing: noisy
network:
  kind: dsrnn
total_steps: 10000000
# The shipped run (runs/dsrnn_turtlebot_noisy) started from stage 1's best.pt at 0.86M steps
# (validation 0.74 / 0.26 / 0.00), while stage 1 went on training.
init_from: runs/dsrnn_turtlebot/checkpoints/best.pt
init_skip: []
# --- tuned for this CPU ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
