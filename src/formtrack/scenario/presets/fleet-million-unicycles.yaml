name: fleet-million-unicycles
description: "Scale (not in the paper): a chain of 10^6 unicycles, gamma1 with approximate velocities, on a circle; run it with --metrics-only"
robots:
  model: unicycle
  count: 1000000
  # R_i at origin + (i-1) spacing: R_1 500 km behind, the leader R_n at (0, 0) = m(0)
  layout: {type: line, origin: [-499999.5, 0], spacing: [0.5, 0], heading: 0}
formation:
  repeat: [-0.5, 0]
path: {type: circle, center: [0, 5], radius: 5, omega: 0.05, phase: -1.5707963267948966}
control: {law: gamma1, velocities: approximate, k: 1, km: 1, tau: 0.05, filter_init: measured}
simulation: {mode: sampled, t_final: 8, dt: 0.008, engine: auto}
