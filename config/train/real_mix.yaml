# DS-RNN among recorded crowds (issue 17, part 4): the FoV 360 robot trained on ORCA crowds and
# on replayed ETH/UCY pedestrians together, tested on scenes it never saw.
#
# Split (fixed, chosen before any result on it): train among eth (fastest walkers, 27 people at
# most), univ (densest, 52) and zara1 (20); hold out hotel (ETH's second scene) and zara2 (UCY's),
# one held-out scene from each dataset. Validation: seeds 0..99 of the FoV 360 experiment and of
# each training scene, pooled (crowdnav_dsrnn.rl.ppo.validate); the held-out scenes are never
# played during training or model selection. Test: cases 0..499 of hotel and zara2
# (crowdnav real-crowds --scenes hotel,zara2), beside the ORCA-only model on the same cases.
#
# Batch: 64 environments, 16 on the FoV 360 ORCA crowd and 16 per training scene, every
# environment's human slots padded to univ's 52 (crowdnav_dsrnn.sim.env.MixedCrowdVectorEnv).
# Warm start: every weight of the shipped FoV 360 model (same robot, so the action head is kept
# too); the learning rate decays linearly to 0 over the run (anneal_lr, our option), half the
# 4e-4 the FoV models were trained at, as a fine-tuning step.
# Needs the ETH/UCY files (data/ethucy or $CROWDNAV_ETHUCY_DIR).
experiment: fov360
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
