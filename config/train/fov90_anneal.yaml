# DS-RNN FoV 90: fine-tuning the shipped model with a decaying learning rate (issue 16, part B).
#
# Why: at the constant lr 4e-4 of config/train/fov90.yaml, validation success peaked at 0.87
# (4.61M steps, the shipped model; re-validation 0.816) and then oscillated between 0.63 and 0.84
# up to 6.2M steps (results/NOTES.md): the step size is too large to settle near the optimum.
# Here every weight starts from models/dsrnn_fov90.pt (same robot, so the action head and log_std
# too) and the learning rate falls linearly from 1e-4 to 0 over 1.5M steps (anneal_lr, our
# option; the reference keeps it constant). Picked by validation, then `crowdnav export
# --revalidate 500`, as every model. The RNN+Attn ablation gets the same schedule
# (fov90_anneal_rnn_attn.yaml) so the comparison stays fair.
experiment: fov90
network:
  kind: dsrnn
total_steps: 1500000
init_from: dsrnn_fov90.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 1.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
