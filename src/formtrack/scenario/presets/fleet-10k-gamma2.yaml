name: fleet-10k-gamma2
description: "Scale (not in the paper): 10^4 point robots, gamma2 with approximate velocities, the leader starting 1 m off the path: estimation errors grow down the chain (docs/analysis.md)"
robots:
  model: point
  count: 10000
  layout: {type: line, origin: [-4999.5, 0], spacing: [0.5, 0]}
formation:
  repeat: [-0.5, 0]
path: {type: circle, center: [0, 6], radius: 5, omega: 0.2, phase: -1.5707963267948966}
control: {law: gamma2, velocities: approximate, k: 1, km: 1, tau: 0.05, filter_init: measured}
simulation: {mode: sampled, t_final: 8, dt: 0.008, output_dt: 0.2, engine: auto}
