"""Equations of motion of a flexible-joint robot, for any transmission.

With symbols as in :mod:`hvsa_control.model.links` and :mod:`hvsa_control.model.transmission`
(003 eqs. 1-3 generalised to m motors):

    M(q) qdd + C(q, qd) qd + g(q) = tau_J + tau_ext          (links, qdd by ABA)
    B theta_dd + tau_M + f_f theta_d = u                     (motors)

Energy: ``E = 1/2 qd^T M qd + 1/2 theta_d^T B theta_d + V_g(q) + U(q, theta)`` changes at the
rate ``dE/dt = qd . tau_ext + theta_d . u - f_f |theta_d|^2 - dissipation``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio

from hvsa_control.model.robot import FlexibleJointRobot

FloatArray = np.ndarray


def accelerations(robot: FlexibleJointRobot, data: pinocchio.Data, q: FloatArray,
                  qd: FloatArray, theta: FloatArray, theta_d: FloatArray, u: FloatArray,
                  tau_ext: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(qdd, theta_dd) in rad/s^2 for motor torques u and external link torques tau_ext (N m)."""
    tau_j, tau_m = robot.transmission.forces(q, qd, theta, theta_d)
    qdd = robot.links.forward_dynamics(data, q, qd, tau_j + tau_ext)
    motors = robot.motors
    theta_dd = (u - tau_m - motors.friction * theta_d) / motors.inertia
    return qdd, theta_dd


@dataclass(frozen=True)
class Energy:
    """Energy of a flexible-joint robot, J."""

    link_kinetic: float
    motor_kinetic: float
    gravity: float
    elastic: float

    @property
    def total(self) -> float:
        return self.link_kinetic + self.motor_kinetic + self.gravity + self.elastic


def energy(robot: FlexibleJointRobot, data: pinocchio.Data, q: FloatArray, qd: FloatArray,
           theta: FloatArray, theta_d: FloatArray) -> Energy:
    """Kinetic, gravitational and elastic energy at a state."""
    links = robot.links
    return Energy(links.kinetic_energy(data, q, qd),
                  0.5 * float(theta_d @ (robot.motors.inertia * theta_d)),
                  links.potential_energy(data, q),
                  robot.transmission.potential_energy(q, theta))


def power_in(robot: FlexibleJointRobot, q: FloatArray, qd: FloatArray, theta: FloatArray,
             theta_d: FloatArray, u: FloatArray, tau_ext: FloatArray) -> float:
    """dE/dt: power in at the motor and environment ports minus friction and damping, W."""
    friction = float(theta_d @ (robot.motors.friction * theta_d))
    return (float(qd @ tau_ext) + float(theta_d @ u) - friction
            - robot.transmission.dissipation(q, qd, theta, theta_d))
