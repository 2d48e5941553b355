collision_rate: 0.025333333333333333
success_rate: 0.9746666666666667
timeout_rate: 0.0
transitions: 100000
