# Simulator config this run trains on.
scenario: fov
time_step: 0.25
time_limit: 50.0
circle_radius: 6.0
arena_half_width: 6.0
robot_goal_min_dist: 6.0
group_robot_circle_radius: 5.5
group_rotation_step: 0.2
group_center_range: 3.0
group_min_size: 4
group_max_size: 10
group_member_radius: 0.3
max_moving_in_group_env: 4
observation_frame: world
dummy_position:
- 15.0
- 15.0
robot:
  kinematics: holonomic
  radius: 0.3
  v_pref: 1.5
  fov_deg: 360.0
  initial_heading: 1.5707963267948966
  max_delta_v: 0.1
  max_delta_theta: 0.1
  min_speed: 0.0
  max_angular_speed: 1.0
  max_linear_accel: 0.0
  max_angular_accel: 0.0
  camera_yaw: 0.0
  goal_radius: 0.0
humans:
  num_humans: 5
  num_humans_range: null
  radius: 0.3
  v_pref: 1.0
  randomize_attributes: true
  radius_range:
  - 0.3
  - 0.5
  v_pref_range:
  - 0.5
  - 2.0
  preferred_speed: v_pref
  start_noise: 0.5
  overtakers: 1
  overtaker_speed_range:
  - 1.3
  - 2.0
  overtaker_gap_range:
  - 2.0
  - 5.0
  goal_change_interval: 5.0
  goal_change_chance: 0.25
  end_goal_change_chance: 1.0
  orca:
    neighbor_dist: 10.0
    max_neighbors: 32
    time_horizon: 5.0
    time_horizon_obst: 5.0
    safety_space: 0.15
    radius_margin: 0.01
    responsibility: 0.5
  slots: 0
reward:
  success: 10.0
  collision: -20.0
  timeout: 0.0
  discomfort_dist: 0.25
  discomfort_penalty_factor: 10.0
  potential_factor: 2.0
  spin_penalty_factor: 2.0
  back_penalty_factor: 2.0
  time_penalty: 0.0
sensing:
  max_range: 0.0
  min_range: 0.0
  occlusion: false
  occlusion_threshold: 0.5
  occlusion_rays: 9
  range_bins: []
  detection_prob: []
  start_prob: []
  position_noise: []
  confirm_delay: 0.0
  max_age: 0.0
  id_switch_rate: 0.0
  false_positive_rate: 0.0
  false_positive_duration: 0.0
  latency: 0.0
  forget_lost: false
  source: ''
replay:
  source: ''
  data_dir: ''
  frame_step: 0.4
  frame_id_step: 0.0
  scale: 1.0
  crossing_length: 10.0
  crossing_jitter_deg: 20.0
  crossing_offset: 1.0
  start_clear_time: 1.0
  goal_linger_time: 2.0
  max_tries: 100
  extend_tracks: 0.0
fidelity:
  heading: false
  group_layout: false
  first_goals: false
  goal_redraws: false
  timeout: false
  sampled_collisions: false
