# Issue 17: the overtaker crowd alone, from the ORCA-only model that does best in held-out zara2
# (models/dsrnn_fov360_anneal.pt: 0.944 / 0.056). Every env plays config/experiments/
# fov360_overtakers.yaml (the fast ORCA crowd, one of its 5 humans starting behind the robot and
# walking past its goal at 1.3-2.0 m/s), four times the overtaker episodes per step of
# real_mix_overtakers.yaml. Every weight of the start, lr 5e-5 -> 0 over 1.5M steps. Validation is
# the overtaker crowd; the start is re-validated there too (`crowdnav export --checkpoint
# --run-crowds`). `crowdnav train --config config/train/fov360_overtakers_anneal.yaml --run-dir
# runs/dsrnn_fov360_overtakers_anneal`.
experiment: fov360_overtakers
network:
  kind: dsrnn
total_steps: 1500000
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
