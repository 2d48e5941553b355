# training config of om_sarl_group10_20.pt (from runs/om_sarl_group10_20/config.yaml; crowdnav train --config om_sarl_group10_20_config.yaml reproduces the run)
experiment: group10_20
sim: {}
sensing: null
fidelity: null
network:
  kind: om_sarl
  cadrl_sizes:
  - 150
  - 100
  - 100
  sarl_mlp1_sizes:
  - 150
  - 100
  sarl_mlp2_sizes:
  - 100
  - 50
  sarl_attention_sizes:
  - 100
  - 100
  sarl_mlp3_sizes:
  - 150
  - 100
  - 100
  om_cell_num: 4
  om_cell_size: 1.0
  rgl_dim: 32
  rgl_embed_sizes:
  - 64
  rgl_layers: 2
  rgl_value_sizes:
  - 100
  - 100
  rgl_motion_sizes:
  - 64
planner:
  gamma: 0.9
  speed_samples: 5
  rotation_samples: 16
  depth: 1
  width: 2
  chunk_rows: 8192
rollout_depth: 1
num_envs: 32
optimizer: sgd
batch_size: 100
il_episodes: 3000
il_epochs: 50
il_lr: 0.001
rl_episodes: 10000
rl_lr: 0.0001
train_batches: 20
steps_per_iteration: 10
target_update_interval: 50
capacity: 100000
epsilon_start: 0.5
epsilon_end: 0.1
epsilon_decay: 4000
motion_coef: 1.0
validate_every: 500
val_episodes: 100
val_num_envs: 50
keep_top_k: 5
checkpoint_every: 200
seed: 1
torch_threads: 1
run_dir: runs/om_sarl_group10_20
init_from: null
