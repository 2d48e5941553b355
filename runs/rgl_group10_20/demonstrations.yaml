collision_rate: 0.013
success_rate: 0.8365
timeout_rate: 0.1505
transitions: 100000
