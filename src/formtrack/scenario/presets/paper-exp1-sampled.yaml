name: paper-exp1-sampled
description: "Experiment 1 (Fig. 8), Section 6.1: unicycles, gamma1 with exact velocities, line formation; sampled at 8 ms, 3 mm camera grid, Create wheel limits"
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
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966, phase: 0}
control: {law: gamma1, velocities: exact, k: 1, km: 1, tau: null, filter_init: zero}
simulation: {mode: sampled, t_final: 40, dt: 0.008}
sensing: {quantization: 0.003, seed: 1}
