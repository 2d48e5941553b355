# The policy node on the real TurtleBot 2i (Kobuki base, RealSense D435 for people):
#   ros2 run crowdnav_dsrnn policy_node --ros-args --params-file config/turtlebot.yaml \
#     -r cmd_vel:=/commands/velocity
# One entry per field of crowdnav_dsrnn.control.controller.PolicyNodeConfig and
# crowdnav_dsrnn.health.NodeIOConfig. Floats need a decimal point (ROS parameters are typed).
policy_node:
  ros__parameters:
    # DS-RNN trained for this robot: differential drive, the D435's 69.4 deg view, the sensing
    # model fitted to perception_node (config/experiments/turtlebot.yaml, issue 11).
    model: dsrnn_turtlebot.pt
    experiment: turtlebot
    lockstep: false
    # Not `odom`: the Kobuki driver owns that frame (turtlebot.launch.py sets crowdnav_odom on
    # localization_node and perception_node too).
    nav_frame: crowdnav_odom
    input_timeout: 0.5
    # The paper's TurtleBot stopped within 0.6 m of its goal.
    goal_tolerance: 0.6
    # The model's own limits (config/experiments/turtlebot.yaml); the node applies the same
    # mapping (crowdnav_dsrnn.sim.kernels.diff_drive_command) and can only tighten them.
    max_linear_speed: 0.7
    max_angular_speed: 2.0
    max_linear_accel: 1.0
    max_angular_accel: 4.0
    track_timeout: 5.0
    # The Kobuki driver takes geometry_msgs/Twist; its base frame is base_footprint.
    stamped_cmd_vel: false
    base_frame: base_footprint
    # Inputs (crowdnav_dsrnn.health.NodeIOConfig): false = BEST_EFFORT, which matches best-effort
    # (sensor-data QoS) and reliable publishers; true = RELIABLE, reliable publishers only (the
    # simulated graph sets it). Warn "no messages on <topic> for N s" after silence_timeout (wall s).
    reliable_inputs: false
    silence_timeout: 5.0
