# Issue 17: what speed headroom buys a DS-RNN among recorded crowds. The hotel goal is below every
# method at the paper's 1.0 m/s robot; ORCA with a 1.5 m/s cap meets it (0.976 / 0.024,
# results/levers/robot_v1.5/). This is the shipped real-crowd model's run
# (real_mix_fast_anneal_lr1e-4.yaml: the fast ORCA crowd in 16 of 64 envs, eth, univ and zara1 in
# 16 each, hotel and zara2 held out) on a robot that may drive at up to 1.5 m/s (sim.robot.v_pref,
# NOT the paper's robot; the replayed crowds get the same robot), from every weight of
# models/dsrnn_real_mix_fast_anneal_lr1e-4.pt (v_pref is part of the robot node's input), lr 1e-4
# -> 0 over 1.2M steps. A measurement for the decision the issue needs, not a grid model:
# `crowdnav train --config config/train/real_mix_robot_v1.5.yaml --run-dir runs/dsrnn_real_mix_robot_v1.5`.
# Needs the ETH/UCY files (data/ethucy or $CROWDNAV_ETHUCY_DIR).
experiment: fov360_fast_humans
sim:
  robot:
    v_pref: 1.5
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
lr: 1.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
