# Issue 17, hotel at the paper's 1.0 m/s robot: a second fine-tune of the shipped overtaker model
# (models/dsrnn_fov360_overtakers_anneal.pt: held-out hotel 0.794 / 0.114, zara2 0.966 / 0.034)
# with two overtakers among the five humans of every episode instead of one (humans.overtakers 2,
# our option; each starts 2-5 m behind the robot's start near its line and walks past its goal at
# 1.3-2.0 m/s, ignoring the robot). The first fine-tune's lesson was that the from-behind crowd
# helps when it is in every environment; this doubles it. Every weight of the start, lr 5e-5 -> 0
# over 1.2M steps. It trains among ORCA humans only, so every recorded scene stays held out.
# Validation is this run's crowd; the start is re-validated on it (`crowdnav export
# runs/dsrnn_fov360_overtakers2_anneal --checkpoint models/dsrnn_fov360_overtakers_anneal.pt
# --run-crowds --revalidate 500`).
# `crowdnav train --config config/train/fov360_overtakers2_anneal.yaml --run-dir runs/dsrnn_fov360_overtakers2_anneal`.
experiment: fov360_overtakers
sim:
  humans:
    overtakers: 2
network:
  kind: dsrnn
total_steps: 1200000
init_from: dsrnn_fov360_overtakers_anneal.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 5.0e-5
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
