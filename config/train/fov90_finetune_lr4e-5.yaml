# DS-RNN FoV 90: the schedule that brought FoV 180 to the goal (issue 16, part B; results/NOTES.md),
# stage 1. The paper's own learning rate, 4e-5, held constant, from every weight of
# models/dsrnn_fov90.pt (lr 4e-4), as fov180_finetune_lr4e-5.yaml did from models/dsrnn_fov180.pt.
# 1.5M steps: FoV 180's pick came at 0.864M of its 3M, and its later checkpoints re-validated lower.
# The shipped FoV 90 model is the 1e-4 -> 0 fine-tune of the same base (fov90_anneal.yaml), so
# validation decides between them. Picked by validation, then `crowdnav export --revalidate 500`:
# `crowdnav train --config config/train/fov90_finetune_lr4e-5.yaml --run-dir runs/dsrnn_fov90_lr4e-5`.
experiment: fov90
network:
  kind: dsrnn
total_steps: 1500000
init_from: dsrnn_fov90.pt
init_skip: []
anneal_lr: false
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-5
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
