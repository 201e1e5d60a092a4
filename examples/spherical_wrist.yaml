# 3-dof spherical wrist, orientation-only RMRC (Campa et al. 2006 structure): passing.
arm: spherical_wrist
controller: rmrc
task: orientation
gains:
  Kp: 1          # unused by the orientation task, still validated
  Ko: 12
  Kv: 30
trajectory:
  start_q: ready
  interpolation: squad
  waypoints:
    - delta_orientation: {axis_angle_deg: [1, 0, 0, 25]}
      duration: 1.5
    - delta_orientation: {axis_angle_deg: [0, 1, 0, 20]}
      duration: 1.5
requirements:
  initial_error: {orientation_deg: 30, velocity: 0.3}
  min_singularity_margin: 0.2
  control_rate_hz: 500
  settle_time_s: 4.0
