# Issue 17: what speed headroom buys the overtaker model, for the decision the issue needs (the
# hotel goal is below every method at the paper's 1.0 m/s robot; ORCA capped at 1.5 m/s meets
# both held-out goals, results/levers/robot_v1.5/). The overtaker crowd alone
# (config/experiments/fov360_overtakers.yaml) on a robot that may drive at up to 1.5 m/s
# (sim.robot.v_pref, NOT the paper's robot), from every weight of
# models/dsrnn_fov360_overtakers_anneal.pt (v_pref is part of the robot node's input), lr 1e-4 ->
# 0 over 1.2M steps, as real_mix_robot_v1.5.yaml. ORCA humans only, so every recorded scene is
# held out. A measurement, not a grid model:
# `crowdnav train --config config/train/fov360_overtakers_robot_v1.5.yaml --run-dir runs/dsrnn_fov360_overtakers_robot_v1.5`.
experiment: fov360_overtakers
sim:
  robot:
    v_pref: 1.5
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
