"""The flexible-joint plant for any robot of :mod:`hvsa_control.model` (n joints, m motors).

State ``x = (q, qd, theta, theta_d)`` (n, n, m, m entries; rad, rad/s, rad, rad/s):

    q'       = qd
    qd'      = ABA(q, qd, tau_J + tau_ext)          = M^-1 (tau_J + tau_ext - C qd - g)
    theta'   = theta_d
    theta_d' = B^-1 (u - tau_M - f_f theta_d)

with ``(tau_J, tau_M)`` from the robot's transmission (see :mod:`hvsa_control.model.dynamics`).
For a linear elastic transmission the spring and motor parts are linear in x: one precomputed
matrix product gives them and tau_J together; only ABA depends on the configuration.

The plant owns one scratch ``pinocchio.Data``; make one plant per thread or per run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hvsa_control.model.dynamics import accelerations, Energy, energy, power_in
from hvsa_control.model.robot import FlexibleJointRobot
from hvsa_sim.plants import StackedStatePlant

FloatArray = np.ndarray
TorqueSignal = Callable[[float], FloatArray]


@dataclass
class FlexibleJointOutputs:
    """What a simulator publishes besides the state.

    Attributes:
        link_torque: tau_J, the transmission's torque on the links, N m.
        motor_load: tau_M, the transmission's torque back on the motors, N m.
    """

    link_torque: FloatArray
    motor_load: FloatArray


class FlexibleJointPlant(StackedStatePlant):
    """Flexible-joint robot dynamics for the integrator.

    Args:
        robot: the true robot (the controller gets its own, possibly different, model).
    """

    def __init__(self, robot: FlexibleJointRobot) -> None:
        self.robot = robot
        self.n = n = robot.n
        self.m = m = robot.m
        self.data = robot.create_data()
        self._forward = robot.links.forward_dynamics
        self._inv_b = 1.0 / robot.motors.inertia
        size = 2 * (n + m)
        # The linear part: x' = A x + (0, qdd, 0, B^-1 u) and tau_J = W x (linear elastic).
        a = np.zeros((size, size))
        a[:n, n:2 * n] = np.eye(n)
        a[2 * n:2 * n + m, 2 * n + m:] = np.eye(m)
        linear = robot.linear_elastic
        self._w: FloatArray | None = None
        if linear is not None:
            k, d = np.diag(linear.stiffness), np.diag(linear.damping)
            w = np.hstack((-k, -d, k, d))
            a[2 * n + m:] = -(self._inv_b[:, None] * w)
            self._w = w
        a[2 * n + m:, 2 * n + m:] -= np.diag(self._inv_b * robot.motors.friction)
        self._a = a
        self._aw = np.vstack((a, self._w)) if self._w is not None else a
        self._zero_tau = np.zeros(n)

    def derivative(self, x: FloatArray, u: FloatArray, tau_ext: FloatArray) -> FloatArray:
        """dx/dt for motor torques u (N m, m) and external link torques tau_ext (N m, n).

        The general path through the transmission protocol (any transmission); the
        integrator's :meth:`dynamics` uses the precomputed linear form where there is one.
        """
        s = self.unpack(x)
        qdd, theta_dd = accelerations(self.robot, self.data, s.q, s.qd, s.theta, s.theta_d,
                                      np.asarray(u, dtype=float), np.asarray(tau_ext,
                                                                             dtype=float))
        return np.concatenate((s.qd, qdd, s.theta_d, theta_dd))

    def dynamics(self, u: FloatArray, tau_ext: TorqueSignal | None = None
                 ) -> Callable[[float, FloatArray], FloatArray]:
        """``f(t, x)`` for the integrator, with u held and tau_ext a function of time.

        Each distinct stage time evaluates tau_ext once (RK4 uses t + dt/2 twice).
        """
        n, m = self.n, self.m
        data, forward = self.data, self._forward
        w = self._w
        u_term = np.zeros(self.state_size)
        u_term[2 * n + m:] = self._inv_b * np.asarray(u, dtype=float)
        zero = self._zero_tau
        cached_t: float | None = None
        cached_tau = zero

        def external(t: float) -> FloatArray:
            nonlocal cached_t, cached_tau
            if tau_ext is None:
                return zero
            if t != cached_t:
                cached_t, cached_tau = t, np.asarray(tau_ext(t), dtype=float)
            return cached_tau

        if w is not None:
            # One product gives the linear part of xdot and tau_J: y = [A; W] x.
            aw = self._aw
            size = self.state_size
            if tau_ext is None:
                def f_free(t: float, x: FloatArray) -> FloatArray:
                    # No external torque: one Python call and one addition fewer per stage.
                    y = aw @ x
                    out = y[:size] + u_term
                    out[n:2 * n] = forward(data, x[:n], x[n:2 * n], y[size:])
                    return out

                return f_free

            def f_linear(t: float, x: FloatArray) -> FloatArray:
                y = aw @ x
                out = y[:size] + u_term
                out[n:2 * n] = forward(data, x[:n], x[n:2 * n], y[size:] + external(t))
                return out

            return f_linear

        transmission = self.robot.transmission
        friction = self.robot.motors.friction
        inv_b = self._inv_b
        u_arr = np.asarray(u, dtype=float)

        def f_general(t: float, x: FloatArray) -> FloatArray:
            q, qd = x[:n], x[n:2 * n]
            theta, theta_d = x[2 * n:2 * n + m], x[2 * n + m:]
            tau_j, tau_m = transmission.forces(q, qd, theta, theta_d)
            qdd = forward(data, q, qd, tau_j + external(t))
            return np.concatenate((qd, qdd, theta_d,
                                   (u_arr - tau_m - friction * theta_d) * inv_b))

        return f_general

    def outputs(self, x: FloatArray) -> FlexibleJointOutputs:
        s = self.unpack(x)
        tau_j, tau_m = self.robot.transmission.forces(s.q, s.qd, s.theta, s.theta_d)
        return FlexibleJointOutputs(tau_j, tau_m)

    def energy(self, x: FloatArray) -> Energy:
        """Kinetic, gravitational and elastic energy at state x, J."""
        s = self.unpack(x)
        return energy(self.robot, self.data, s.q, s.qd, s.theta, s.theta_d)

    def power_in(self, x: FloatArray, u: FloatArray, tau_ext: FloatArray) -> float:
        """dE/dt at state x for inputs u and tau_ext, W."""
        s = self.unpack(x)
        return power_in(self.robot, s.q, s.qd, s.theta, s.theta_d, u, tau_ext)
