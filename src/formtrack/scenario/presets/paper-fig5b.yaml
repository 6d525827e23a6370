name: paper-fig5b
description: "Fig. 5(b)/6(b) and Table 1, Section 4: gamma2 (eq. 18) with approximate velocities, tau = 0.5"
robots:
  model: point
  initial: [[-1, 3], [2, 2], [2, 5]]
formation:
  offsets: [[0, -4], [-3, 2]]
path: {type: circle, center: [3, 3], radius: 1, omega: 0.2, phase: 0}
control: {law: gamma2, velocities: approximate, k: 1, km: 1, tau: 0.5, filter_init: zero}
simulation: {mode: continuous, t_final: 40, output_dt: 0.01}
