# Issue 17: real_mix_overtakers.yaml with people's velocities as input. Among overtakers the
# real-crowd model did not learn to step aside (results/NOTES.md); a DS-RNN sees positions only
# and must infer a walker's speed through its RNN. network.human_velocity (our option) adds each
# person's last observed velocity to the spatial edge, with zero weight at the warm start, so the
# start computes what models/dsrnn_real_mix_fast_anneal_lr1e-4.pt does. The same crowds (one
# overtaker among the 5 ORCA humans in 16 of 64 envs; eth, univ, zara1 in 16 each; hotel and zara2
# held out); lr 1e-4 -> 0 over 0.9M steps (the velocity run of real_mix_fast_velocity.yaml started
# at 1e-4). `crowdnav train --config config/train/real_mix_overtakers_velocity.yaml --run-dir
# runs/dsrnn_real_mix_overtakers_velocity`. Needs the ETH/UCY files.
experiment: fov360_overtakers
network:
  kind: dsrnn
  human_velocity: true
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 900000
init_from: dsrnn_real_mix_fast_anneal_lr1e-4.pt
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
