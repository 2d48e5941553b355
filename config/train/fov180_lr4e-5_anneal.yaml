# DS-RNN FoV 180: the constant-4e-5 fine-tune (fov180_finetune_lr4e-5.yaml, shipped as
# models/dsrnn_fov180_lr4e-5.pt) met success and time but collides in 0.038 of the test cases
# against the 0.03 goal (issue 16, part B), and its later, faster checkpoints re-validated lower.
# This run starts from every weight of that pick and lets the same step size fall linearly to 0
# over 1M steps (anneal_lr, our option), so the policy settles near where it was picked instead of
# drifting on to faster paths. Picked by validation, then `crowdnav export --revalidate 500`, as
# every model: `crowdnav train --config config/train/fov180_lr4e-5_anneal.yaml --run-dir
# runs/dsrnn_fov180_lr4e-5_anneal`.
experiment: fov180
network:
  kind: dsrnn
total_steps: 1000000
init_from: dsrnn_fov180_lr4e-5.pt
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
