# RNN+Attn Group, 10 humans only, the twin of DS-RNN's group10_anneal.yaml so that the ablation
# stays fair: one model for the 10-human experiment, as the paper trains one
# model per experiment (its Group env keeps the number of humans fixed in each episode; our shipped
# Group model plays 10, 15 and 20 humans after training among 10-20). The 10-human navigation time
# is the Group goal left in issue 16, part B: 13.68 s against the paper's 13.51 s, and the 10-20
# fine-tunes' candidates all re-validate at 13.8-14.4 s among 10-20 humans (results/NOTES.md).
#
# Every weight starts from models/rnn_attn_group10_20_anneal.pt (the per-human layers are shared
# across slots, so 20 slots warm-start 10); the learning rate falls linearly from 5e-5 to 0 over
# 1.2M steps (anneal_lr, our option), half the 10-20 fine-tune's start, as a fine-tune of an
# already-annealed model. Picked by validation among 10 humans, then `crowdnav export --revalidate
# 500`, as every model. DS-RNN has the same schedule (group10_anneal.yaml).
experiment: group10
network:
  kind: rnn_attn
total_steps: 1200000
init_from: rnn_attn_group10_20_anneal.pt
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
