# Spherical wrist driven towards its singularity (q2 = 0: axes 1 and 3 align). The final
# orientation is the wrist's pose at q = [0, 0.02, 0], where sigma_min(J_o) is about 0.02:
# the singularity_margin check fails.
arm: spherical_wrist
controller: rmrc
task: orientation
gains:
  Kp: 1
  Ko: 12
  Kv: 30
trajectory:
  start_q: [0.0, 0.6, 0.0]
  waypoints:
    - orientation: {wxyz: [0.99995, 0.0, -0.0099998, 0.0]}
      duration: 2.0
requirements:
  initial_error: {orientation_deg: 10, velocity: 0.1}
  min_singularity_margin: 0.1
  control_rate_hz: 500
