# PUMA 560, quaternion RMRC: the passing example with a 45° orientation envelope, which
# fails, with or without --no-sim. The envelope is inside the reduced model's certified set,
# and the four Drake runs from its corners settle; the falsification check (it runs in every
# mode) finds envelope starts (a 45° error about the tool's y axis) from which the wrist
# passes through q5 = 0, its singularity: sigma_min of J falls below min_singularity_margin
# 0.02. roa_envelope and settle_time rest on J full rank along the motion, so they are
# inconclusive: their premise is contradicted, not proved.
arm: puma560
end_effector: link6
controller: rmrc
task: pose
orientation_lift: continuous
gains:
  Kp: 8
  Ko: [8, 8, 8]
  Kv: 40
trajectory:
  start_q: qn                  # or a list of 6 joint angles (rad)
  interpolation: slerp
  time_law: quintic
  waypoints:
    - delta_position: [0.0, 0.10, -0.05]              # base frame, m
      delta_orientation: {axis_angle_deg: [0, 0, 1, 30]}  # about the end-effector's axes
      duration: 2.0
    - delta_position: [0.05, 0.0, 0.05]
      delta_orientation: {axis_angle_deg: [1, 0, 0, -20]}
      duration: 1.5
requirements:
  initial_error: {position_m: 0.05, orientation_deg: 45, velocity: 0.5}
  min_singularity_margin: 0.02
  control_rate_hz: 1000
  settle_time_s: 4.5
  tolerance: {position_m: 0.001, orientation_deg: 0.1}
