# Issue 17, part 4: the control of real_mix_fast_velocity.yaml. The same run without the velocity
# input: every weight of models/dsrnn_real_mix_fast.pt, the same crowd, validation pool, seed and
# schedule (lr 1e-4 -> 0 over 1.5M steps), network.human_velocity false (the paper's spatial
# edge). What the velocity run gains over this one is the velocity's; what both gain over
# dsrnn_real_mix_fast.pt is the extra 1.5M steps'.
# `crowdnav train --config config/train/real_mix_fast_anneal_lr1e-4.yaml --run-dir
# runs/dsrnn_real_mix_fast_anneal_lr1e-4`. Needs the ETH/UCY files (data/ethucy or
# $CROWDNAV_ETHUCY_DIR).
experiment: fov360_fast_humans
network:
  kind: dsrnn
  human_velocity: false
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 1500000
init_from: dsrnn_real_mix_fast.pt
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
