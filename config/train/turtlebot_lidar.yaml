# Issue 35, part 5: the TurtleBot deployment model seeing all around with the 2D lidar
# (config/experiments/turtlebot_lidar.yaml: the turtlebot.yaml body with a 360 deg view), among the
# paper's invisible humans, with the sensing model fitted to the lidar people pipeline on the
# simulated RPLIDAR A2 (--sensing lidar: config/sensing/rplidar_a2_fitted.yaml, `crowdnav
# perception-fit --experiment turtlebot_lidar --sensor rplidar_a2`). Warm start: every weight of
# models/dsrnn_turtlebot_360.pt (the same body and view on perfect sensing: 0.944 re-validation;
# 0.92 on validation cases 0..199 with the lidar sensing model); lr 3e-5 -> 0 over 2M steps (a
# fine-tune to the pipeline's misses, delays and noise). A first try at lr 1e-4 -> 0 (as
# turtlebot_attentive.yaml) fell on validation from 0.83 to 0.57 within 0.3M steps and was stopped
# (runs/dsrnn_turtlebot_lidar_lr1e-4, not kept): this model's own training swung between 0.79 and
# 0.93 on validation at lr 4e-4. Validation plays the lidar sensing model; the start is re-validated
# there too (`crowdnav export --checkpoint --run-crowds`).
# `crowdnav train --config config/train/turtlebot_lidar.yaml --run-dir runs/dsrnn_turtlebot_lidar`.
experiment: turtlebot_lidar
sensing: lidar
network:
  kind: dsrnn
total_steps: 2000000
init_from: dsrnn_turtlebot_360.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 3.0e-5
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
