# Issue 34: DS-RNN for the TurtleBot 2i among attentive humans (humans.awareness: attentive; the
# attention model's defaults, config/experiments/README or crowdnav_dsrnn.sim.config.AttentionConfig:
# a 180 deg view, 5 m, 0.5 s reaction, forgotten after 2 s out of view, 10 % never notice).
# The robot, camera (69.4 deg) and fitted sensing model of the shipped deployment model
# (models/dsrnn_turtlebot.pt, trained among invisible humans), every weight of which is the warm
# start; lr 1e-4 -> 0 over 3M steps. Validation plays the attentive crowd; the start is
# re-validated there too (`crowdnav export --checkpoint --run-crowds`).
# `crowdnav train --config config/train/turtlebot_attentive.yaml --run-dir runs/dsrnn_turtlebot_attentive`.
experiment: turtlebot
sensing: noisy
sim:
  humans.awareness: attentive
network:
  kind: dsrnn
total_steps: 3000000
init_from: dsrnn_turtlebot.pt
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
