# Parameters of `ros2 run crowdnav_dsrnn lidar_people_node --ros-args --params-file config/lidar_people_node.yaml`.
# One entry per field of perception.lidar_people.LidarPeopleConfig and of crowdnav_dsrnn.health.NodeIOConfig
# (descriptions there and in `ros2 param describe`). Floats must be written with a decimal point.
lidar_people_node:
  ros__parameters:
    # The lidar (picks the shipped leg classifier models/lidar_people_<profile>.json; only
    # rplidar_a2 ships one: `crowdnav lidar-detector --profile <name>` trains another).
    profile: rplidar_a2
    classifier: ""
    # The static transform base -> laser (as the robot's URDF or static_transform_publisher gives
    # it): xyz (m; z = the beam plane's height), yaw (rad; pi for an RPLIDAR mounted cable-backwards).
    mount_xyz: [0.0, 0.0, 0.25]
    mount_yaw: 0.0
    nav_frame: odom
    odom_topic: /crowdnav/odom
    pose_tolerance: 0.3
    human_radius: 0.3
    # Ground-plane tracker (perception.people_tracker).
    n_init: 3
    max_age: 1.0
    gate: 0.8
    publish_age: 0.15
    position_noise: 0.1
    # Fuse perception_node's humans (remap its crowdnav/humans here, e.g. crowdnav/camera_humans);
    # "" = the lidar alone. The camera's view, for tracks it cannot miss.
    camera_humans_topic: ""
    camera_fov_deg: 69.4
    camera_yaw: 0.0
    camera_range: 8.0
    camera_noise: 0.15
    # true: humans at each robot pose, stamped with it (the simulator's lockstep); false: after each scan.
    publish_on_pose: false
    reliable_inputs: false
    silence_timeout: 5.0
