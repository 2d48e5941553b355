# Issue 17, part 4: the velocity lever. Among recorded people the real-crowd models collide with
# people who walk into them from behind, faster than the robot's 1 m/s (hotel: 31 of the 35
# in-view collisions of dsrnn_real_mix_fast re-played, median 122° off the heading, 1.65 m/s; 17
# more with people who had been in the recording for less than a second), results/NOTES.md. The
# paper's spatial edge is the relative position alone, so the spatial edgeRNN must infer a
# person's velocity from a few positions, and has none for someone who just appeared.
# network.human_velocity (our option; CrowdNav++ feeds velocities too) adds each person's last
# observed velocity to the spatial edge. Warm start from every weight of
# models/dsrnn_real_mix_fast.pt with zero weight on the new velocity inputs, so training starts
# from that model's exact outputs; real_mix_fast.yaml's crowd (the fast ORCA walkers in 16 envs;
# eth, univ and zara1 in 48; hotel and zara2 held out), the same validation pool, so the two runs
# compare on it; lr 1e-4 -> 0 over 1.5M steps (the real-mix runs peaked as their decays neared 0).
# `crowdnav train --config config/train/real_mix_fast_velocity.yaml --run-dir
# runs/dsrnn_real_mix_fast_velocity`. Needs the ETH/UCY files (data/ethucy or
# $CROWDNAV_ETHUCY_DIR).
experiment: fov360_fast_humans
network:
  kind: dsrnn
  human_velocity: true
replay_scenes: [eth, univ, zara1]
replay_num_envs: 48
total_steps: 1500000
init_from: dsrnn_real_mix_fast.pt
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
