# PUMA 560, RAC along a squad path: squad has no closed-form sup ||w_d||; condition (64) rests
# on a proved upper bound of it (interval enclosures of the curve, within 1e-4 of the sampled
# maximum), so the gate decides it: a passing gate.
arm: puma560
controller: rac
gains:
  Kpp: 100
  Kvp: 20
  Kpo: 100
  kv: 20
trajectory:
  start_q: qn
  interpolation: squad
  waypoints:
    - delta_orientation: {axis_angle_deg: [0, 0, 1, 20]}
      duration: 1.5
    - delta_orientation: {axis_angle_deg: [1, 0, 0, 15]}
      duration: 1.5
requirements:
  initial_error: {position_m: 0.02, orientation_deg: 20, velocity: 0.2}
  control_rate_hz: 1000
