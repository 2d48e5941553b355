# real_mix.yaml with one change, the lever the held-out failures point at (results/NOTES.md, issue
# 17 part 4): the ORCA humans of the 16 simulated envs walk at their own drawn speed, up to 2 m/s
# (config/experiments/fov360_fast_humans.yaml: humans.preferred_speed v_pref, v_pref_range 0.5-2.0;
# walking speeds then median 1.13, 90th percentile 1.77 m/s) instead of the reference's ~1 m/s.
# The held-out collisions in hotel and zara2 are people from behind at 1.4-1.6 m/s, faster than the robot's 1 m/s, which the ORCA crowd
# almost never shows (3.8 % of its walking speeds above 1 m/s, none above 1.5; eth 91 % and 49 %).
# Same split, warm start, batch, learning rate and length as real_mix.yaml, so the two runs
# compare: `crowdnav train --config config/train/real_mix_fast.yaml --run-dir runs/dsrnn_real_mix_fast`.
# Validation pools seeds 0..99 of this run's ORCA crowd (the fast one) and of each training scene.
# Against that crowd the ORCA-trained models collide 4-5x more often than in FoV 360 (500 cases,
# `crowdnav evaluate --model M --experiment fov360_fast_humans`, results/levers/fov360_fast_humans_*.json).
# Needs the ETH/UCY files (data/ethucy or $CROWDNAV_ETHUCY_DIR).
experiment: fov360_fast_humans
network:
  kind: dsrnn
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 2000000
init_from: dsrnn_fov360.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 2.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
