name: paper-exp3
description: "Experiment 3 (Figs. 10, 12a), Section 6.2: unicycles, gamma1 with approximate velocities (tau = 0.5); continuous time"
robots:
  model: unicycle
  initial: [[2.3679, 1.1637, 1.8659], [1.7655, 1.1773, 1.9130], [1.1632, 1.1920, 1.9660]]
  offset_distance: 0.15
  wheel_radius: 0.03
  axle_length: 0.25
formation:
  offsets: [[0.6, 0], [0.6, 0]]
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966, phase: 0}
control: {law: gamma1, velocities: approximate, k: 1, km: 1, tau: 0.5, filter_init: zero}
simulation: {mode: continuous, t_final: 40, output_dt: 0.01}
