# DS-RNN Group, 10 humans, with a reward term for time: the lever left for the 10-human navigation
# time of issue 16, part B (results/NOTES.md, "Group, 10 humans"). Five step-size schedules with the
# paper's reward leave it at 13.50-13.82 s against the paper's 13.51 s; the robot already drives at
# its top speed (path 13.74 m in 13.79 s on the test cases), so the time is the detour around the
# groups, and the paper's reward pays for a shorter one only through the discount.
#
# sim.reward.time_penalty is our option, NOT the paper's reward: -0.1 on every step (a fifth of the
# progress term at full speed, 2 x 0.25 m). Everything else is group10_anneal.yaml: every weight of
# models/dsrnn_group10_anneal.pt, 10 humans, lr 5e-5 -> 0 over 1.2M steps. Picked by validation
# (success, then collision; the reward plays no part in it), then `crowdnav export --revalidate 500`:
# `crowdnav train --config config/train/group10_time.yaml --run-dir runs/dsrnn_group10_time`.
# RNN+Attn gets the same (group10_time_rnn_attn.yaml).
experiment: group10
sim:
  reward:
    time_penalty: 0.1
network:
  kind: dsrnn
total_steps: 1200000
init_from: dsrnn_group10_anneal.pt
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
