# Parameters of `ros2 run crowdnav_dsrnn perception_node --ros-args --params-file config/perception_node.yaml`.
# One entry per field of perception.config.PerceptionConfig and of crowdnav_dsrnn.health.NodeIOConfig
# (descriptions there and in `ros2 param describe`). Floats must be written with a decimal point
# (ROS parameters are typed).
perception_node:
  ros__parameters:
    # Detector. Empty model: the cached yolov3-tiny (`python -m perception.fetch_weights`);
    # otherwise a Darknet .cfg (with weights) or an .onnx file.
    model: ""
    weights: ""
    person_class: 0
    confidence_threshold: 0.25
    nms_threshold: 0.45
    containment_threshold: 0.8
    input_width: 416
    input_height: 416
    onnx_objectness: true
    num_threads: 0
    # Tracker: hsv (colour histograms), cnn (detector features) or none (SORT, motion only).
    appearance: hsv
    cnn_feature_layer: leaky_9
    n_init: 3
    max_age: 2.0
    max_iou_distance: 0.7
    max_appearance_distance: 0.25
    gallery_size: 50
    # Camera motion compensation: shift the tracks' boxes by the robot's yaw change between frames
    # (from odometry); false = Deep SORT / the reference's pipeline.
    compensate_rotation: true
    measurement_noise: 0.1
    acceleration_noise: 1.0
    # Depth fusion. depth_offset: from the body's visible front to its centre (0.15 m for a
    # person; the simulator's synthetic camera renders 0.3 m radius cylinders: use 0.3 there).
    central_fraction: 0.5
    min_valid_fraction: 0.05
    depth_percentile: 50.0
    min_depth: 0.2
    max_depth: 10.0
    depth_offset: 0.15
    # camera_link (x forward, z up) in base_link, as a URDF joint: xyz (m), rpy (rad).
    camera_xyz: [0.0, 0.0, 1.0]
    camera_rpy: [0.0, 0.0, 0.0]
    # Output and inputs.
    human_radius: 0.3
    nav_frame: odom
    odom_topic: /crowdnav/odom
    sync_slop: 0.02
    pose_tolerance: 0.3
    publish_annotated: true
    # Inputs (crowdnav_dsrnn.health.NodeIOConfig): false = BEST_EFFORT, which matches best-effort
    # (sensor-data QoS) and reliable publishers, but loses frames of large images across processes;
    # true = RELIABLE, reliable publishers only, every frame (the simulated graph sets it).
    # Warn "no messages on <topic> for N s" after silence_timeout (wall s).
    reliable_inputs: false
    silence_timeout: 5.0
