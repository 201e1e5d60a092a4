# PUMA 560, RAC with a soft orientation loop asked to certify a 300° initial orientation
# error with a large velocity error: the certified region does not contain it (roa_envelope
# fails) and the orientation does not settle in time.
arm: puma560
controller: rac
gains:
  Kpp: 100
  Kvp: 20
  Kpo: 4
  kv: 3
trajectory:
  start_q: qn
  waypoints:
    - delta_orientation: {axis_angle_deg: [0, 1, 0, 20]}
      duration: 2.0
requirements:
  initial_error: {position_m: 0.02, orientation_deg: 300, velocity: 1.0}
  control_rate_hz: 1000
  settle_time_s: 3.0
