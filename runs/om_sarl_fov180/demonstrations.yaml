collision_rate: 0.09966666666666667
success_rate: 0.9003333333333333
timeout_rate: 0.0
transitions: 100000
