collision_rate: 0.256
success_rate: 0.744
timeout_rate: 0.0
transitions: 100000
