# Issue 17 on the 1.5 m/s robot, by the issue's letter: ORCA crowds plus recorded crowds of some
# scenes in training, the others held out. From the shipped headroom model
# (models/dsrnn_fov360_overtakers_robot_v1.5_anneal2.pt: ORCA overtaker crowd only; held-out hotel
# 0.916 / 0.040, zara2 0.994 / 0.006, univ 0.896 / 0.104), 16 of 64 envs on its overtaker crowd and 16
# each among eth, univ and zara1 (hotel and zara2 held out, as real_mix.yaml), on the same 1.5 m/s
# robot (sim.robot.v_pref, NOT the paper's robot; the replayed crowds get the same robot). Every
# weight of the start, lr 5e-5 -> 0 over 0.6M steps (what one session's spare hour allows at the
# mix's ~450 env steps/s). Validation pools the overtaker crowd and the three training scenes; the
# start is re-validated on the same pool (`crowdnav export --checkpoint ... --run-crowds`).
# `crowdnav train --config config/train/real_mix_overtakers_robot_v1.5.yaml --run-dir runs/dsrnn_real_mix_overtakers_robot_v1.5`.
# Needs the ETH/UCY files (data/ethucy or $CROWDNAV_ETHUCY_DIR).
experiment: fov360_overtakers
sim:
  robot:
    v_pref: 1.5
network:
  kind: dsrnn
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 600000
init_from: dsrnn_fov360_overtakers_robot_v1.5_anneal2.pt
init_skip: []
anneal_lr: true
# --- tuned for this CPU (see fov360.yaml) ---
num_envs: 64
num_minibatches: 2
lr: 5.0e-5
checkpoint_every: 10
validate_every: 25
val_episodes: 100
torch_threads: 1
