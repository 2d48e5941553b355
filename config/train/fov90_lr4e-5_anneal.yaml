# DS-RNN FoV 90: stage 2 of the schedule that brought FoV 180 to the goal (issue 16, part B).
# Stage 1 (fov90_finetune_lr4e-5.yaml, constant 4e-5 from models/dsrnn_fov90.pt, 1.5M steps)
# re-validated at best 0.842 / 0.156 (its last checkpoint), below the shipped
# models/dsrnn_fov90_anneal.pt (0.856 / 0.144), so it is not shipped
# (results/levers/fov90_lr4e-5_dsrnn_selection.json). As fov180_lr4e-5_anneal.yaml did from its
# stage-1 pick, this run starts from every weight of that pick (outputs/fov90_lr4e-5/
# dsrnn_fov90_lr4e-5.pt, copied into models/ of the run's worktree) and lets the same step size fall
# linearly to 0 over 1M steps. Picked by validation, then `crowdnav export --revalidate 500`:
# `crowdnav train --config config/train/fov90_lr4e-5_anneal.yaml --run-dir runs/dsrnn_fov90_lr4e-5_anneal`.
experiment: fov90
network:
  kind: dsrnn
total_steps: 1000000
init_from: dsrnn_fov90_lr4e-5.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-5
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
