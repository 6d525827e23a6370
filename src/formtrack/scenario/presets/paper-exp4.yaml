name: paper-exp4
description: "Experiment 4 (Figs. 11, 12b), Section 6.2: unicycles, gamma2 with approximate velocities (tau = 0.5); continuous time"
robots:
  model: unicycle
  initial: [[1.8747, 0.7022, 1.3280], [1.3245, 1.3362, 1.6792], [0.6352, 0.6170, 1.4002]]
  offset_distance: 0.15
  wheel_radius: 0.03
  axle_length: 0.25
formation:
  offsets: [[0.6, 0.6], [0.6, -0.6]]
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966, phase: 0}
control: {law: gamma2, velocities: approximate, k: 1, km: 1, tau: 0.5, filter_init: zero}
simulation: {mode: continuous, t_final: 40, output_dt: 0.01}
