collision_rate: 0.018333333333333333
success_rate: 0.83
timeout_rate: 0.15166666666666667
transitions: 100000
