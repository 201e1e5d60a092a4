# PUMA 560, RMRC whose velocity gain is too high for a 500 Hz controller (Kv T = 3.2 > 2):
# the gate fails sampled_data, and the simulation shows the torque limits blown.
arm: puma560
controller: rmrc
gains:
  Kp: 8
  Ko: 8
  Kv: 1600
trajectory:
  start_q: qn
  waypoints:
    - delta_position: [0.0, 0.05, 0.0]
      duration: 2.0
requirements:
  initial_error: {position_m: 0.02, orientation_deg: 10, velocity: 0.1}
  min_singularity_margin: 0.02
  control_rate_hz: 500
  settle_time_s: 3.0
