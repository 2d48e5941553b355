# Issue 34: DS-RNN FoV 360 (the paper's holonomic robot) among attentive humans
# (humans.awareness: attentive, the attention model's defaults: crowdnav_dsrnn.sim.config.AttentionConfig).
# Every weight starts from the shipped FoV 360 model (models/dsrnn_fov360_anneal.pt, trained among
# invisible humans); lr 5e-5 -> 0 over 3M steps. Validation plays the attentive crowd.
# `crowdnav train --config config/train/fov360_attentive.yaml --run-dir runs/dsrnn_fov360_attentive`.
experiment: fov360
sim:
  humans.awareness: attentive
network:
  kind: dsrnn
total_steps: 3000000
init_from: dsrnn_fov360_anneal.pt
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
