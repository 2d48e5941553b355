# Issue 17, part 4: the real-crowd model among people who catch it from behind. In held-out hotel
# and zara2 most collisions are people walking into the robot from behind at 1.4-1.8 m/s, faster
# than its 1 m/s, and the model sees them and does not step aside (results/NOTES.md). A spread of
# fast ORCA walkers did not teach it (real_mix_fast.yaml): few of them ever come from behind.
# Here one of the 5 ORCA humans of every simulated episode is an overtaker (our option
# humans.overtakers, config/experiments/fov360_overtakers.yaml): it starts 2-5 m behind the robot's
# start and walks past its goal at 1.3-2.0 m/s, ignoring the robot. The rest is the shipped
# real-crowd model's setting (real_mix_fast_anneal_lr1e-4.yaml): every weight of
# models/dsrnn_real_mix_fast_anneal_lr1e-4.pt, 16 of 64 envs on the ORCA crowd and 16 each among
# eth, univ and zara1 (hotel and zara2 held out), lr 5e-5 -> 0 over 1.2M steps (a fine-tune of
# an annealed model, as group10_anneal.yaml). Validation pools the overtaker crowd and the three
# training scenes; the start is re-validated on the same pool (`crowdnav export --checkpoint`).
# `crowdnav train --config config/train/real_mix_overtakers.yaml --run-dir runs/dsrnn_real_mix_overtakers`.
# Needs the ETH/UCY files (data/ethucy or $CROWDNAV_ETHUCY_DIR).
experiment: fov360_overtakers
network:
  kind: dsrnn
  human_velocity: false
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 1200000
init_from: dsrnn_real_mix_fast_anneal_lr1e-4.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 5.0e-5
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
