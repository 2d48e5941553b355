collision_rate: 0.095
success_rate: 0.905
timeout_rate: 0.0
transitions: 78950
