name: operator-points
description: "Operator console (formtrack console operator-points): 3 point robots, gamma2 with approximate velocities; an operator drives the leader online (Section 2)"
robots:
  model: point
  initial: [[-1.1, 0.3], [-0.6, -0.2], [0.0, 0.0]]
formation:
  offsets: [[-0.5, 0], [-0.5, 0]]
path: {type: operator, start: [0.0, 0.0], max_speed: 0.3, max_accel: 0.6}
control: {law: gamma2, velocities: approximate, k: 2, km: 2, tau: 0.1, filter_init: measured}
simulation: {mode: sampled, t_final: 60, dt: 0.02}
