# training config of dsrnn_real_mix_attentive.pt (from runs/dsrnn_real_mix_attentive/config.yaml; crowdnav train --config dsrnn_real_mix_attentive_config.yaml reproduces the run)
experiment: fov360_overtakers
sim:
  humans.awareness: attentive
sensing: null
fidelity: null
network:
  kind: dsrnn
  human_mask: true
  human_velocity: false
  robot_node_dim: 7
  temporal_edge_dim: 2
  spatial_edge_dim: 2
  action_dim: 2
  robot_bottleneck_size: 3
  robot_embedding_size: 64
  edge_input_embedding_size: 64
  edge_rnn_size: 256
  attention_size: 64
  edge_embedding_size: 64
  node_rnn_size: 128
  output_size: 256
  head_hidden_size: 256
  log_std_init: 0.0
  sarl_mlp1_sizes:
  - 150
  - 100
  sarl_mlp2_sizes:
  - 100
  - 64
  sarl_attention_sizes:
  - 100
  - 100
replay_scenes:
- eth
- zara1
- zara2
replay_num_envs: 48
total_steps: 2000000
num_envs: 64
num_steps: 30
num_minibatches: 2
update_epochs: 5
lr: 0.0001
adam_eps: 1.0e-05
anneal_lr: true
gamma: 0.99
gae_lambda: 0.95
clip_coef: 0.2
clip_vloss: true
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
norm_adv: true
seed: 1
torch_threads: 1
device: cpu
checkpoint_every: 10
validate_every: 50
val_episodes: 100
val_num_envs: 50
keep_top_k: 5
log_every: 1
run_dir: runs/dsrnn_real_mix_attentive
init_from: dsrnn_fov360_overtakers_anneal.pt
init_skip: []
