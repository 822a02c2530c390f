# Paper 000 (Wimboeck, Ott, Hirzinger), Sec. V: antagonistic joint, Table II parameters.
# Pretension 0 -> 5 sqrt(2) N m from t = 0 (C4 ramp, 1 s), link move 0 -> 0.2 rad at t = 2 s
# (C4 rest-to-rest, 0.5 s), first-order filtered 1 N m external torque step at t = 4 s (10 ms).
# Sample time 0.1 ms for integration and control, as in the paper.
name: antagonistic_pd_perturbed
description: motor PD, controller model with the Sec. V.C errors
duration: 6.0            # s
dt: 1.0e-4               # s, RK4 step
control_period: 1.0e-4   # s
record_period: 1.0e-3    # s, bag sample period (1 kHz)
plant:
  # Table II: M = 1 kg m^2 (urdf/antagonistic_joint.urdf, through Pinocchio), M_theta = 0.5
  # kg m^2, P = [1, -1], k_t = 500 N m/rad, gamma = 1 1/rad, f_f0 = 0.001 N m s/rad
  # (config/robots/antagonistic_joint.yaml); joint `joint`, motors motor_1/2, tendons tendon_1/2.
  robot: antagonistic_joint
controller:
  law: motor_pd
  gains:                          # paper 000, eq. (52)
    kp: [[250.0, 0.0], [0.0, 250.0]]   # N m / rad
    kd: [[25.0, 0.0], [0.0, 25.0]]     # N m s / rad
    feedforward: true
  model_scale:                    # Sec. V.C: 1.3 f_f0 and 0.7 M_theta in the controller
    motor_friction: 1.3
    motor_inertia: 0.7
timeline:
  - {at: 0.0, pretension: {value: [7.0710678118654755], ramp: 1.0}}   # 5 sqrt(2) N m
  - {at: 2.0, trajectory: {goal: [0.2], duration: 0.5}}
  - {at: 4.0, external_torque: {value: [1.0], time_constant: 0.01}}
analysis:
  tracking_window: [2.0, 4.0]   # s
  settle_window: 0.5            # s
  force_sample_time: 1.9        # s
