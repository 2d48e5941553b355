# Issue 17: how much speed headroom a DS-RNN needs in held-out hotel. ORCA meets the hotel goal
# with a 1.2 m/s cap (results/levers/robot_v1.2/); this is fov360_overtakers_robot_v1.5.yaml with
# that cap: the overtaker crowd alone (config/experiments/fov360_overtakers.yaml) on a robot that
# may drive at up to 1.2 m/s (sim.robot.v_pref, NOT the paper's robot), from every weight of
# models/dsrnn_fov360_overtakers_anneal.pt, lr 1e-4 -> 0 over 1.2M steps. ORCA humans only, so
# every recorded scene is held out. A measurement for the decision, not a grid model:
# `crowdnav train --config config/train/fov360_overtakers_robot_v1.2.yaml --run-dir runs/dsrnn_fov360_overtakers_robot_v1.2`.
experiment: fov360_overtakers
sim:
  robot:
    v_pref: 1.2
network:
  kind: dsrnn
total_steps: 1200000
init_from: dsrnn_fov360_overtakers_anneal.pt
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
