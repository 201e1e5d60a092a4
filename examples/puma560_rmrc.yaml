# PUMA 560, quaternion RMRC with its velocity loop: a passing gate.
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
  # The falsification check sizes this envelope: from 30° on, some starts near the wrist
  # singularity command more than joint 6's torque limit, at 0.5 rad/s joint 1's; at 45° the
  # wrist runs through its singularity (puma560_rmrc_wrist_singularity.yaml).
  initial_error: {position_m: 0.05, orientation_deg: 20, velocity: 0.2}
  min_singularity_margin: 0.02
  control_rate_hz: 1000
  settle_time_s: 4.5
  tolerance: {position_m: 0.001, orientation_deg: 0.1}
