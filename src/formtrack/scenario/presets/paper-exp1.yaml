name: paper-exp1
description: "Experiment 1 (Fig. 8), Section 6.1: unicycles, gamma1 with exact velocities, line formation; continuous time"
robots:
  model: unicycle
  initial: [[2.23, 0.68, 1.56], [1.69, 0.68, 1.50], [1.14, 0.66, 1.65]]
  offset_distance: 0.15
  wheel_radius: 0.03
  axle_length: 0.25
formation:
  offsets: [[0.6, 0], [0.6, 0]]
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966, phase: 0}
control: {law: gamma1, velocities: exact, k: 1, km: 1, tau: null, filter_init: zero}
simulation: {mode: continuous, t_final: 40, output_dt: 0.01}
