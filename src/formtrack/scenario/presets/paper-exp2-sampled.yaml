name: paper-exp2-sampled
description: "Experiment 2 (Fig. 9), Section 6.1: unicycles, gamma2 with exact velocities, triangle formation; sampled at 8 ms, 3 mm camera grid, Create wheel limits"
robots:
  model: unicycle
  initial: [[2.26, 0.70, 1.68], [2.03, 1.45, 2.85], [1.03, 0.65, 0.68]]
  offset_distance: 0.15
  wheel_radius: 0.03
  axle_length: 0.25
  max_wheel_speed: 16.666666666666668   # the Create's 500 mm/s rim speed
  quantize_commands: true                 # Drive Direct takes integer mm/s
formation:
  offsets: [[0.6, 0.6], [0.6, -0.6]]
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966, phase: 0}
control: {law: gamma2, velocities: exact, k: 1, km: 1, tau: null, filter_init: zero}
simulation: {mode: sampled, t_final: 40, dt: 0.008}
sensing: {quantization: 0.003, seed: 1}
