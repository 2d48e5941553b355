# OM-SARL (Chen et al., ICRA 2019, "Crowd-Robot Interaction": SARL with a local occupancy map)
# trained by Deep V-Learning on the FoV environment, robot FoV 360 deg, 5 humans (paper Table I,
# "FoV 360"): `crowdnav train-dvl --config config/train/om_sarl_fov360.yaml`.
# The Group model: --set experiment=group10_20 (and a --run-dir of its own). FoV 90 and 180 deg
# use om_sarl_fov_limited.yaml (Adam: with this SGD imitation diverged there).
# Settings not listed here keep DVLConfig's defaults (crowdnav_dsrnn/rl/dvl.py): CrowdNav's
# train.config (3,000 ORCA demonstrations, 50 IL epochs, 10,000 RL episodes, batch 100, SGD with
# momentum, target network every 50 episodes, epsilon 0.5 -> 0.1 over 4,000 episodes, memory
# 100,000, gamma 0.9) with the learning rates divided by ten for our reward scale (il_lr 0.001,
# rl_lr 0.0001; see DVLConfig.il_lr).
#
# Tuned for this CPU (2 cores, no GPU):
# - train_batches 20 instead of 100 minibatches per finished episode (CrowdNav's 100 would be
#   1M minibatches, ~1.5 h of updates alone at the ~5 ms per OM-SARL minibatch measured on the
#   loaded machine).
# - num_envs 32 episodes played together, lookahead of all 32 x 81 candidates in one network call.
# - validation (100 episodes, seeds 0..99) every 500 episodes, checkpoint every 200 episodes.
experiment: fov360
network:
  kind: om_sarl
optimizer: sgd
# --- tuned for this CPU ---
num_envs: 32
train_batches: 20
validate_every: 500
checkpoint_every: 200
