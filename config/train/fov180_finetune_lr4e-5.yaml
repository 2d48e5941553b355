# DS-RNN FoV 180: the lever left untried in issue 16, part B (results/NOTES.md). The linear decay
# of fov180_anneal.yaml (1e-4 -> 0 over 1.5M steps) bought time, not safety (re-validation at most
# 0.926 / 0.072, 9.9-11.0 s, against the shipped model's 0.944 / 0.056, 12.78 s). This fine-tune
# keeps the step size constant at the paper's own learning rate, 4e-5 (REFERENCE.md "PPO"; ten
# times below the 4e-4 the shipped model was trained at), for 3M steps from every weight of
# models/dsrnn_fov180.pt. Picked by validation, then `crowdnav export --revalidate 500`, as every
# model: `crowdnav train --config config/train/fov180_finetune_lr4e-5.yaml --run-dir
# runs/dsrnn_fov180_lr4e-5`.
experiment: fov180
network:
  kind: dsrnn
total_steps: 3000000
init_from: dsrnn_fov180.pt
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
