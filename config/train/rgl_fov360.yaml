# RGL (Chen et al., IROS 2020, "Relational Graph Learning for Crowd Navigation") trained by
# Deep V-Learning on the FoV environment, robot FoV 360 deg, 5 humans (paper Table I, "FoV 360"):
# `crowdnav train-dvl --config config/train/rgl_fov360.yaml`.
# The other experiments: --set experiment=fov90 | fov180 | group10_20 (and a --run-dir of their own).
# RGL's own training config (ChanganVR/RelationalGraphLearning, configs/icra_benchmark/config.py
# and mp_separate.py): Adam, lr 0.001 for imitation and RL (Adam's steps do not grow with the
# reward scale, so they are kept), 2,000 ORCA demonstrations, target network every 1,000
# episodes, separate graphs for the value and the state predictor, one-step lookahead while
# training. Evaluation plans with a depth-2, width-2 tree search (RGL's multi-step lookahead; its
# test script takes the depth and width as options): planner.depth / planner.width.
# Other settings: DVLConfig's defaults (CrowdNav's, see config/train/cadrl_fov360.yaml).
#
# Tuned for this CPU (2 cores, no GPU):
# - train_batches 20 instead of 100 minibatches per finished episode.
# - num_envs 32 episodes played together; validation every 500 episodes (depth 2: 3 x 81 candidate
#   states per step), checkpoint every 200 episodes.
experiment: fov360
network:
  kind: rgl
optimizer: adam
il_episodes: 2000
il_lr: 0.001
rl_lr: 0.001
target_update_interval: 1000
planner:
  depth: 2
  width: 2
rollout_depth: 1
# --- tuned for this CPU ---
num_envs: 32
train_batches: 20
validate_every: 500
checkpoint_every: 200
