# OM-SARL (Chen et al., ICRA 2019) by Deep V-Learning in the FoV environment with a limited field
# of view: `crowdnav train-dvl --config config/train/om_sarl_fov_limited.yaml --run-dir
# runs/om_sarl_fov180` (FoV 180 deg), and `--set experiment=fov90 --run-dir runs/om_sarl_fov90`.
#
# Our deviation from CrowdNav, on purpose: Adam at lr 0.001 in imitation and in RL (RGL's optimizer
# and rates in CrowdNav's rgl.config) instead of SGD with momentum. With SGD (om_sarl_fov360.yaml,
# the reference setting, still the default of DVLConfig) imitation diverged in limited FoV: the FoV
# 180 deg value loss went to NaN at epoch 24, the FoV 90 deg network died at epoch 9 (loss 88.3
# from then on). In limited FoV the observation extrapolates humans out of view at their last
# velocity, up to ~40 m away in the demonstrations, so the inputs are far larger than at FoV 360
# deg (where SGD converges, 40 -> 5). Measured on those runs' memories: 25 IL epochs, SGD 40.7 ->
# 28.3, Adam 38.8 -> 5.9 (FoV 180); 8 epochs, SGD 85.0 -> 76.3, Adam 78.6 -> 45.1 (FoV 90). A short
# run (800 RL episodes) then reached validation 0.96 success with rl_lr 0.001 against 0.92 with
# 0.0001. Everything else as om_sarl_fov360.yaml.
experiment: fov180
network:
  kind: om_sarl
optimizer: adam
il_lr: 0.001
rl_lr: 0.001
# --- tuned for this CPU (see om_sarl_fov360.yaml) ---
num_envs: 32
train_batches: 20
validate_every: 500
checkpoint_every: 200
