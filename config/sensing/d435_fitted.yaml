# Sensing model fitted to perception_node's pipeline on the synthetic D435 camera.
# Written by `crowdnav perception-fit --experiment turtlebot --episodes 200 --first-episode 0 --from-data results/perception_fit/fit.json`; the measurements are in results/perception_fit/fit.json.
# Load with --sensing noisy (or this path). Fields: crowdnav_dsrnn.sim.config.SensingConfig.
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
  - 0.3333
  - 0.8802
  - 0.8836
  - 0.884
  - 0.8456
  - 0.8319
  - 0.7006
  - 0.839
  start_prob:
  - 0.1527
  - 0.391
  - 0.4757
  - 0.4178
  - 0.4145
  - 0.6967
  - 0.3474
  - 0.2595
  position_noise:
  - 0.1732
  - 0.1187
  - 0.1041
  - 0.1131
  - 0.1129
  - 0.1102
  - 0.1117
  - 0.1155
  confirm_delay: 0.5
  max_age: 2.0
  id_switch_rate: 0.01522
  false_positive_rate: 0.00212
  false_positive_duration: 0.25
  latency: 0.1119
  source: crowdnav perception-fit (perception_node pipeline on the synthetic D435,
    9454 frames)
