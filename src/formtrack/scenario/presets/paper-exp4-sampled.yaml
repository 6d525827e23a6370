name: paper-exp4-sampled
description: "Experiment 4 (Figs. 11, 12b), Section 6.2: unicycles, gamma2 with approximate velocities (tau = 0.5); sampled at 8 ms, 3 mm camera grid, Create wheel limits"
robots:
  model: unicycle
  initial: [[1.8747, 0.7022, 1.3280], [1.3245, 1.3362, 1.6792], [0.6352, 0.6170, 1.4002]]
  offset_distance: 0.15
  wheel_radius: 0.03
  axle_length: 0.25
  max_wheel_speed: 16.666666666666668   # the Create's 500 mm/s rim speed
  quantize_commands: true                 # Drive Direct takes integer mm/s
formation:
  offsets: [[0.6, 0.6], [0.6, -0.6]]
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966, phase: 0}
control: {law: gamma2, velocities: approximate, k: 1, km: 1, tau: 0.5, filter_init: zero}
simulation: {mode: sampled, t_final: 40, dt: 0.008}
sensing: {quantization: 0.003, seed: 1}
