# Issue 17, hotel at the paper's 1.0 m/s robot: a second pass of fov360_overtakers_anneal.yaml on
# the same crowd (one overtaker in five humans; two per episode did not help,
# fov360_overtakers2_anneal.yaml). The same second pass on the 1.5 m/s robot raised re-validation
# from 0.920 to 0.970 (fov360_overtakers_robot_v1.5_anneal2.yaml). Every weight of
# models/dsrnn_fov360_overtakers_anneal.pt, lr 5e-5 -> 0 over 1.2M steps; ORCA humans only, so every
# recorded scene stays held out. The start is re-validated on the same episodes (`crowdnav export
# runs/dsrnn_fov360_overtakers_anneal2 --checkpoint models/dsrnn_fov360_overtakers_anneal.pt
# --run-crowds --revalidate 500`).
# `crowdnav train --config config/train/fov360_overtakers_anneal2.yaml --run-dir runs/dsrnn_fov360_overtakers_anneal2`.
experiment: fov360_overtakers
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
