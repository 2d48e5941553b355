# DS-RNN for the TurtleBot 2i, stage 3 of the curriculum (issue 11): fine-tuning with less
# exploration noise.
#
# Why: stages 1 and 2 kept PPO's state-independent log_std near where it started (0 = std 1.0 in
# the normalised action, i.e. +-2 rad/s of noise on omega); after 2.6M stage-2 steps it was still
# -0.27 (std 0.76, entropy 2.30 in runs/dsrnn_turtlebot_noisy/progress.csv), so the rollouts were
# dominated by random turning, and validation (deterministic actions) plateaued at 0.51-0.66.
# Here every weight comes from the shipped stage-2 model except log_std, which restarts at -1.2
# (std 0.30: +-0.6 rad/s, +-0.1 m/s) and is learned from there; the learning rate decays linearly
# to 0 over the run (anneal_lr, our option; the reference keeps it constant).
# Sensing: the fitted model (config/sensing/d435_fitted.yaml), as stage 2.
experiment: turtlebot
sensing: noisy
network:
  kind: dsrnn
  log_std_init: -1.2
total_steps: 6000000
init_from: dsrnn_turtlebot.pt
init_skip: [log_std]
anneal_lr: true
# --- tuned for this CPU ---
num_envs: 64
num_minibatches: 2
lr: 2.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
