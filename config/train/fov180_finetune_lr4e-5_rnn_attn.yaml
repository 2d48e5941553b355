# RNN+Attn FoV 180 (the ablation): the same fine-tune as fov180_finetune_lr4e-5.yaml (issue 16,
# part B; constant lr 4e-5 for 3M steps), from models/rnn_attn_fov180.pt, so that DS-RNN and
# RNN+Attn keep the same training settings: `crowdnav train --config
# config/train/fov180_finetune_lr4e-5_rnn_attn.yaml --run-dir runs/rnn_attn_fov180_lr4e-5`.
experiment: fov180
network:
  kind: rnn_attn
total_steps: 3000000
init_from: rnn_attn_fov180.pt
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
