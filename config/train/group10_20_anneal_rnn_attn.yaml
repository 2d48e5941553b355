# RNN+Attn Group (the ablation): the same fine-tuning as group10_20_anneal.yaml (issue 16, part B),
# from models/rnn_attn_group10_20.pt, so that DS-RNN and RNN+Attn keep the same training settings.
experiment: group10_20
network:
  kind: rnn_attn
total_steps: 1500000
init_from: rnn_attn_group10_20.pt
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
