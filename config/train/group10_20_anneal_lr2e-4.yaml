# DS-RNN Group (10-20 humans): the one lever left for the last Group goal of issue 16, part B
# (results/NOTES.md). group10_20_anneal.yaml (lr 1e-4 -> 0 over 1.5M steps from
# models/dsrnn_group10_20.pt) brought 15 and 20 humans to the goal, but 10 humans take 13.68 s
# against the paper's 13.51 s, and that run's validation time sat at 14.0-14.1 s for its last 0.6M
# steps while the step size went to zero. The same schedule from twice the starting rate, 2e-4 (half
# the paper-protocol model's constant 4e-4), where the FoV 180 fine-tune showed a larger step size
# buying time. Picked by validation, then `crowdnav export --revalidate 500`, as every model:
# `crowdnav train --config config/train/group10_20_anneal_lr2e-4.yaml --run-dir
# runs/dsrnn_group10_20_anneal_lr2e-4`. If it helps, RNN+Attn gets the same schedule
# (group10_20_anneal_rnn_attn.yaml with lr 2e-4) so the ablation stays fair.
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
lr: 2.0e-4
checkpoint_every: 10
validate_every: 50
val_episodes: 100
torch_threads: 1
