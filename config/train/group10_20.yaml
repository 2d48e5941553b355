# DS-RNN (the paper's network) trained with PPO on the Group environment with 10..20 humans per
# episode (one policy evaluated on group10 / group15 / group20; paper Table I, "10 / 15 / 20
# humans").
# Settings not listed here keep the paper's / reference code's PPO values (TrainConfig in
# crowdnav_dsrnn/rl/ppo.py: 12 envs, 30-step rollouts, 5 epochs x 2 minibatches, lr 4e-5,
# clip 0.2, gamma 0.99, GAE 0.95). Delete the "tuned for this CPU" block to train exactly with
# the paper's setting.
#
# Tuned for this CPU (2 cores, no GPU):
# - num_envs 64 instead of 12: the PPO update dominates the cost (~90%) and grows sub-linearly
#   with the batch. Measured end-to-end with DS-RNN (bench/train_throughput.py, 2 threads, FoV
#   env): 12 envs ~190 env-steps/s, 64 envs ~590, i.e. 10M steps in ~5 h instead of ~15 h.
# - num_minibatches stays 2 (32 whole envs x 30 steps each): smaller minibatches cost more per
#   env step on this CPU (4 minibatches measured ~1.6x slower per update).
# - lr 4e-4 instead of 4e-5: 64 envs x 30 steps = 1,920 steps per update, 5.3x the paper's 360,
#   so there are 5.3x fewer gradient steps per env step; each gradient averages more samples
#   (less noise), which allows the larger step. Measured on FoV 360 (runs/dsrnn_fov360): lr 2e-4
#   reached val success 0.03 at 0.19M steps (approx KL 0.001-0.005), lr 4e-4 reached 0.16 there
#   (KL 0.015-0.03, clip fraction ~0.2) and 0.97 at 2.78M. Every shipped model uses 4e-4.
# - checkpoint every 10 updates (~20k steps, under a minute), validation (100 episodes, seeds
#   0..99) every 50 updates (~96k steps).
# torch_threads stays 2 (best on idle cores). When other jobs share the cores, use --set
# torch_threads=1: torch's threads busy-wait at each op's barrier, and 2 threads on 2 busy
# cores measured 10-100x slower than 1.
# 20-human episodes cost more network time than 5-human ones: ~445 env-steps/s measured at
# 64 envs (DS-RNN), so 10M steps take ~6-7 h.
experiment: group10_20
network:
  kind: dsrnn
total_steps: 10000000
# --- tuned for this CPU ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
