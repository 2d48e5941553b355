# DS-RNN Group (10-20 humans): the lr-decay fine-tuning that brought FoV 360 to the goal
# (fov360_anneal.yaml; issue 16, part B), applied to the shipped Group model, which meets success
# and collision at 10, 15 and 20 humans but takes 14.18 s at 10 humans against the paper's 13.51 s.
#
# Every weight starts from models/dsrnn_group10_20.pt and the learning rate falls linearly from
# 1e-4 to 0 over 1.5M steps (anneal_lr, our option; the reference keeps lr constant). Picked by
# validation, then `crowdnav export --revalidate 500`, as every model. RNN+Attn gets the same
# schedule (group10_20_anneal_rnn_attn.yaml) so the ablation stays fair.
experiment: group10_20
network:
  kind: dsrnn
total_steps: 1500000
init_from: dsrnn_group10_20.pt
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
