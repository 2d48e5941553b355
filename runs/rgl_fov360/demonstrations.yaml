collision_rate: 0.023
success_rate: 0.977
timeout_rate: 0.0
transitions: 83040
