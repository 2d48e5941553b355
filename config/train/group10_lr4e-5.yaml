# DS-RNN Group, 10 humans only, more steps at the paper's constant learning rate: the schedule that
# made FoV 180 faster (fov180_finetune_lr4e-5.yaml: 12.56 -> 10.91 s on the test cases), for the
# Group goal left in issue 16, part B. The 10-human model (group10_anneal.yaml,
# models/dsrnn_group10_anneal.pt) meets success and collision but takes 13.79 s on the test
# cases against the paper's 13.51 s; every lr-decay candidate of the Group runs re-validated at
# 13.5-14.4 s, where RGL takes 12.32 s at 0.996 success on the same cases.
#
# Every weight starts from models/dsrnn_group10_anneal.pt; the learning rate is the paper's 4e-5
# (REFERENCE.md "PPO"), held constant for 1.5M steps. Picked by validation among 10 humans, then
# `crowdnav export --revalidate 500`, as every model. RNN+Attn gets the same schedule
# (group10_lr4e-5_rnn_attn.yaml) if the DS-RNN run ships.
experiment: group10
network:
  kind: dsrnn
total_steps: 1500000
init_from: dsrnn_group10_anneal.pt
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
