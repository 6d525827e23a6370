name: paper-fig3a
description: "Fig. 3(a), Section 3: gamma1 (eq. 4) with exact velocities, n = 3, k = km = 1"
robots:
  model: point
  initial: [[-1, 3], [2, 2], [2, 5]]
formation:
  offsets: [[0, -4], [-3, 2]]
path: {type: circle, center: [3, 3], radius: 1, omega: 0.2, phase: 0}
control: {law: gamma1, velocities: exact, k: 1, km: 1, tau: null, filter_init: zero}
simulation: {mode: continuous, t_final: 40, output_dt: 0.01}
