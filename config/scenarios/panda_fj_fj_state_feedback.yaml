# Paper 003's law fj_state_feedback (torque feedback (eq. 8) plus motor PD (eq. 10), the state feedback of Sec. 3) on the 7-joint Panda with elastic joints
# (robot panda_fj: example_robot_data's URDF through Pinocchio, with gravity). Starts at rest in
# the ready pose, the motors at the static deflection theta = q + K^-1 g(q) that holds it; moves
# every joint at t = 0.5 s (C4 rest-to-rest, 1 s) and steps a 2 N m external torque on
# panda_joint4 at t = 2 s (10 ms). Control at 1 kHz, RK4 at 10 kHz.
name: panda_fj_fj_state_feedback
description: Panda with elastic joints, fj_state_feedback, 7-joint move and torque step
duration: 3.0            # s
dt: 1.0e-4               # s, RK4 step
control_period: 1.0e-3   # s
record_period: 1.0e-3    # s
plant:
  robot: panda_fj
  initial:
    q: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]           # rad, ready pose
    theta: [0.0, -0.7855800921771027, -2.9406402505443617e-05, -2.3551884740284446,
            0.00021128206203363742, 1.5715553881784425, 0.785398]         # rad, q + K^-1 g(q)
controller:
  law: fj_state_feedback
  gains:                          # D_theta / B_theta < 300 / s: stable at 1 kHz
    k_theta: [2000.0, 2000.0, 2000.0, 2000.0, 500.0, 500.0, 500.0]   # N m / rad
    d_theta: [100.0, 100.0, 80.0, 80.0, 20.0, 20.0, 20.0]         # N m s / rad
    b_theta: [0.3, 0.3, 0.23, 0.23, 0.1, 0.1, 0.1]         # kg m^2, about B / 2
    d_s: [9.62, 9.62, 9.62, 9.62, 1.318, 1.318, 1.318]  # N m s / rad, D
timeline:
  - {at: 0.5, trajectory: {goal: [0.3, -0.5, 0.2, -2.0, 0.2, 1.8, 1.0], duration: 1.0}}
  - {at: 2.0, external_torque: {value: [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0], time_constant: 0.01}}
analysis:
  tracking_window: [0.5, 2.0]   # s
  settle_window: 0.5            # s
  force_sample_time: 0.4        # s
