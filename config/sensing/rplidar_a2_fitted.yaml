# Sensing model fitted to the lidar people pipeline on the simulated rplidar_a2.
# Written by `crowdnav perception-fit --experiment turtlebot_lidar --episodes 200 --first-episode 0 --sensor rplidar_a2`; the measurements are in results/perception_fit/rplidar_a2.json.gz.
# Load with --sensing lidar (or this path). Fields: crowdnav_dsrnn.sim.config.SensingConfig.
sensing:
  max_range: 0.0
  min_range: 0.0
  occlusion: true
  occlusion_threshold: 0.5
  occlusion_rays: 9
  range_bins:
  - 1.0
  - 2.0
  - 3.0
  - 4.0
  - 5.0
  - 6.0
  - 8.0
  detection_prob:
  - 1.0
  - 1.0
  - 0.9985
  - 0.9941
  - 0.986
  - 0.9573
  - 0.8818
  - 0.8002
  start_prob:
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 0.7683
  - 0.262
  position_noise:
  - 0.0329
  - 0.0326
  - 0.041
  - 0.0504
  - 0.058
  - 0.0651
  - 0.0621
  - 0.0805
  confirm_delay: 0.25
  max_age: 1.0
  id_switch_rate: 0.00938
  false_positive_rate: 0.01051
  false_positive_duration: 0.8145
  latency: 0.0336
  forget_lost: false
  source: crowdnav perception-fit (lidar people pipeline on the simulated rplidar_a2,
    11801 frames)
