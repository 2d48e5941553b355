# Parameters of `ros2 run sim_bridge crowdsim_node --ros-args --params-file config/crowdsim_node.yaml`.
# One entry per field of sim_bridge.episodes.CrowdSimNodeConfig.
crowdsim_node:
  ros__parameters:
    experiment: fov360
    # Test cases first_case .. first_case + num_episodes - 1 (seed 1000 + k).
    first_case: 0
    num_episodes: 10
    # 1.0 = wall clock; 0.0 = as fast as the policy answers (needs lockstep).
    real_time_factor: 1.0
    # Step only after the policy answered each state: results independent of machine speed.
    lockstep: true
    # Real time: the fraction of a step perception has for a camera frame before the clock tick that
    # fires the policy's timer (multiples of 1/8; 0.75 lets a 120 ms detector finish each frame).
    policy_phase: 0.5
    answer_timeout: 5.0
    goal_ack_timeout: 10.0
    # Nothing from the policy (cmd_vel, goal status) for this long while waiting on it (in real time
    # all through an episode, the goal re-published as a probe after each second of silence): it is
    # dead, the run stops with an error (exit code 1) instead of playing frozen-robot episodes.
    # An episode with a step the policy did not command (answer_timeout) is published "scored": false.
    peer_timeout: 60.0
    start_topic: ""
    # true = publish only the humans inside the robot's FoV, as a camera would.
    apply_fov: false
    nav_frame: odom
    gif_path: ""
    gif_episode: 0
    # Publish a synthetic D435 RGB-D camera (realsense-ros topics) for a perception node in the loop;
    # its camera_link in base_link, as a URDF joint: xyz (m), rpy (rad).
    camera: false
    camera_xyz: [0.0, 0.0, 1.0]
    camera_rpy: [0.0, 0.0, 0.0]
    # Publish a simulated 2D lidar's LaserScan on scan (frame laser) at its own rate: rplidar_a1,
    # rplidar_a2, rplidar_a3 or lds_02 ("" = none); the laser frame in base_link (z = beam height)
    # and the clutter along the room's walls (objects per metre; 0 = bare walls).
    lidar: ""
    lidar_xyz: [0.0, 0.0, 0.25]
    lidar_yaw: 0.0
    lidar_clutter: 0.5
