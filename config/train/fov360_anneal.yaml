# DS-RNN FoV 360: the fine-tuning that helped FoV 90 (fov90_anneal.yaml; issue 16, part B), applied
# to the shipped FoV 360 model, which meets success and collision (0.980 / 0.020) but takes 14.20 s
# on the test cases against the paper's 11.79 s; at FoV 90 the same fine-tuning cut 11.93 s to 10.72 s.
#
# Every weight starts from models/dsrnn_fov360.pt and the learning rate falls linearly from 1e-4 to
# 0 over 1.5M steps (anneal_lr, our option; the reference keeps lr constant). Picked by validation,
# then `crowdnav export --revalidate 500`, as every model. RNN+Attn gets the same schedule
# (fov360_anneal_rnn_attn.yaml) so the ablation stays fair.
experiment: fov360
network:
  kind: dsrnn
total_steps: 1500000
init_from: dsrnn_fov360.pt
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
