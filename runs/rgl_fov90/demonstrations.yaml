collision_rate: 0.2585
success_rate: 0.7415
timeout_rate: 0.0
transitions: 66687
