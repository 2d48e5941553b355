# Issue 34, goal 2: DS-RNN for recorded crowds of people who see the robot, held out on hotel and
# univ. Among attentive people (humans.awareness: attentive, the attention model's defaults) the
# ORCA-only models reach 0.85 (hotel) and 0.916 (univ) (results/humans/attentive/real/); most of the
# loss is collisions with people who walk into the robot from behind and timeouts in hotel's dense
# flow. Here 16 of the 64 envs play the overtaker ORCA crowd (config/experiments/fov360_overtakers.yaml)
# and 16 each the recorded crowds of eth, zara1 and zara2, every person attentive (recorded people
# who notice the robot step aside, crowdnav_dsrnn.sim.attention); hotel and univ are held out, the
# scenes of the goal. Warm start: every weight of models/dsrnn_fov360_overtakers_anneal.pt (trained
# among ORCA crowds only, never a recording); lr 1e-4 -> 0 over 2M steps. Validation pools the
# overtaker crowd and the three training scenes; the start is re-validated on the same pool
# (`crowdnav export --checkpoint --run-crowds`).
# `crowdnav train --config config/train/real_mix_attentive.yaml --run-dir runs/dsrnn_real_mix_attentive`.
experiment: fov360_overtakers
sim:
  humans.awareness: attentive
network:
  kind: dsrnn
  human_velocity: false
replay_scenes: [eth, zara1, zara2]
replay_num_envs: 48
total_steps: 2000000
init_from: dsrnn_fov360_overtakers_anneal.pt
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
