# Parameters of `ros2 run crowdnav_dsrnn localization_node --ros-args --params-file config/localization_node.yaml`.
# One entry per field of crowdnav_dsrnn.control.localization.LocalizationConfig and of
# crowdnav_dsrnn.health.NodeIOConfig.
localization_node:
  ros__parameters:
    # Mounting pose of the T265 body frame in the robot's base frame (a URDF joint's xyz / rpy).
    camera_xyz: [0.0, 0.0, 0.0]
    camera_rpy: [0.0, 0.0, 0.0]
    # REP 105: the T265's twist is in its body frame.
    twist_in_child_frame: true
    # The robot starts at initial_pose; also on `ros2 service call /localization_node/rezero std_srvs/srv/Trigger`.
    zero_on_start: true
    initial_pose: [0.0, 0.0, 0.0]
    nav_frame: odom
    base_frame: base_link
    max_speed: 3.0
    # A pose whose x or y standard deviation (m, sqrt of the pose covariance's diagonal) is above
    # this is dropped as low confidence. Kobuki wheel odometry publishes a fixed 0.1 m^2 (0.32 m);
    # realsense-ros's T265 0.01 x 10^(3 - confidence) m^2: 0.1 m high, 0.32 m medium, 1 m low.
    # Raise it for a source whose covariance grows without bound (an EKF fed velocities only).
    max_position_std: 0.5
    # Inputs (crowdnav_dsrnn.health.NodeIOConfig): false = BEST_EFFORT, which matches best-effort
    # (sensor-data QoS) and reliable publishers; true = RELIABLE, reliable publishers only (the
    # simulated graph sets it). Warn "no messages on <topic> for N s" after silence_timeout (wall s).
    reliable_inputs: false
    silence_timeout: 5.0
