# Issue 17, part 4: the next lever after real_mix.yaml and real_mix_fast.yaml (results/NOTES.md).
# Along real_mix's run the pooled validation success fell from 0.83 to 0.73 and rose again only in
# the last 400k steps, as the decaying learning rate neared zero (0.73 -> 0.865 at 2M steps); in
# issue 16 a constant small step (the paper's 4e-5, config/train/fov180_finetune_lr4e-5.yaml) kept
# improving FoV 180 over 3M steps where decays had stalled. This run keeps that step size for 3M
# steps from every weight of models/dsrnn_real_mix.pt, with real_mix_fast.yaml's crowd: the fast
# ORCA walkers (v_pref 0.5-2.0 m/s at their own speed) in the 16 simulated envs, eth, univ and
# zara1 in the other 48; hotel and zara2 stay held out. Validation pools seeds 0..99 of the fast
# ORCA crowd and of each training scene, as real_mix_fast's, so the two runs compare on it:
# `crowdnav train --config config/train/real_mix_fast_finetune_lr4e-5.yaml --run-dir
# runs/dsrnn_real_mix_fast_lr4e-5`. Needs the ETH/UCY files (data/ethucy or
# $CROWDNAV_ETHUCY_DIR).
# Measured and stopped at 0.83M of 3M steps (2,200 s): its 100-episode pooled validation stayed at
# 0.80-0.85 (0.82 at 96k, 0.82 at 768k), no rise; the core went to real_mix_fast_velocity.yaml.
# Its resume state was not kept.
experiment: fov360_fast_humans
network:
  kind: dsrnn
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 3000000
init_from: dsrnn_real_mix.pt
init_skip: []
anneal_lr: false
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 4.0e-5
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
