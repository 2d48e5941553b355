# Parameters of `ros2 run crowdnav_dsrnn policy_node --ros-args --params-file config/policy_node.yaml`.
# One entry per field of crowdnav_dsrnn.control.controller.PolicyNodeConfig and of
# crowdnav_dsrnn.health.NodeIOConfig (descriptions there and in `ros2 param describe`). Floats must
# be written with a decimal point (ROS parameters are typed).
policy_node:
  ros__parameters:
    # A checkpoint (relative paths are also looked up in the package's models/), or orca / sf.
    model: dsrnn_fov360_anneal.pt
    # The experiment the policy drives (dt, robot, FoV; name or YAML path). Empty: a checkpoint's
    # training experiment, fov360 for a baseline. A checkpoint must fit it (kinematics, dt).
    experiment: ""
    lockstep: false
    nav_frame: odom
    input_timeout: 0.5
    # The simulator's success radius is the robot radius (0.3 m); the paper's TurtleBot used 0.6 m.
    goal_tolerance: 0.3
    max_linear_speed: 1.0
    max_angular_speed: 1.0
    # 0.0 = no limit (the simulated robot has none); a Kobuki is comfortable below about 1.0 m/s^2.
    max_linear_accel: 0.0
    max_angular_accel: 0.0
    track_timeout: 5.0
    # true: geometry_msgs/TwistStamped (stamp now, frame_id base_frame) for ros2_control's
    # diff_drive_controller; false: geometry_msgs/Twist.
    stamped_cmd_vel: false
    base_frame: base_link
    # A humans message larger than this (serialized bytes; ~230 per human) is dropped before it is
    # deserialised (a throttled warning): it bounds the work per message (~40 ms here at the default).
    max_humans_bytes: 524288
    # Inputs (crowdnav_dsrnn.health.NodeIOConfig): false = BEST_EFFORT, which matches best-effort
    # (sensor-data QoS) and reliable publishers; true = RELIABLE, reliable publishers only (the
    # simulated graph sets it). Warn "no messages on <topic> for N s" after silence_timeout (wall s).
    reliable_inputs: false
    silence_timeout: 5.0
