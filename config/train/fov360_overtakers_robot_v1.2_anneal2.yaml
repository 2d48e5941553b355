# Issue 17: a second pass of fov360_overtakers_robot_v1.2.yaml (re-validation still rising at its
# last checkpoint: 0.882, 0.894, 0.908 at 1.06M, 1.15M, 1.2M steps), as the 1.5 m/s run's second
# pass (fov360_overtakers_robot_v1.5_anneal2.yaml, 0.920 -> 0.970). Same crowd and
# robot (the overtaker crowd, 1.2 m/s cap, NOT the paper's robot), every weight of that run's pick,
# lr 5e-5 -> 0 over 1.2M steps. The start is that run's export, so run first:
#   crowdnav train --config config/train/fov360_overtakers_robot_v1.2.yaml --run-dir runs/dsrnn_fov360_overtakers_robot_v1.2
#   crowdnav export runs/dsrnn_fov360_overtakers_robot_v1.2 --out outputs/otv12/dsrnn_fov360_overtakers_robot_v1.2.pt --revalidate 500
# then `crowdnav train --config config/train/fov360_overtakers_robot_v1.2_anneal2.yaml --run-dir runs/dsrnn_fov360_overtakers_robot_v1.2_anneal2`.
experiment: fov360_overtakers
sim:
  robot:
    v_pref: 1.2
network:
  kind: dsrnn
total_steps: 1200000
init_from: outputs/otv12/dsrnn_fov360_overtakers_robot_v1.2.pt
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
