name: operator-exp1
description: "Operator console (formtrack console operator-exp1 --emulate): the Experiment 1 Creates and offsets, gamma1 with approximate velocities; an operator drives the leader online (Section 2)"
robots:
  model: unicycle
  initial: [[2.23, 0.68, 1.56], [1.69, 0.68, 1.50], [1.14, 0.66, 1.65]]
  offset_distance: 0.15
  wheel_radius: 0.03
  axle_length: 0.25
  max_wheel_speed: 16.666666666666668   # the Create's 500 mm/s rim speed
  quantize_commands: true                 # Drive Direct takes integer mm/s
formation:
  offsets: [[0.6, 0], [0.6, 0]]
path: {type: operator, start: [1.13, 0.81], max_speed: 0.15, max_accel: 0.3}
control: {law: gamma1, velocities: approximate, k: 1, km: 1, tau: 0.2, filter_init: measured}
simulation: {mode: sampled, t_final: 120, dt: 0.04}
live:
  safety:
    arena: [[-1.0, -1.2], [4.2, 2.8]]
  emulate:
    view: [[-1.0, -1.2], [4.2, 2.8]]
