"""Fixed-step classical Runge-Kutta (RK4) integration.

The simulator owns time: the control input is held constant over a control period, which may
span several integration steps (zero-order hold, as a sampled controller does).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

FloatArray = np.ndarray
#: Right-hand side ``xdot = f(t, x)``; it may return a reused buffer only if it is not kept.
Dynamics = Callable[[float, FloatArray], FloatArray]


def rk4_step(f: Dynamics, t: float, x: FloatArray, dt: float) -> FloatArray:
    """One RK4 step of size dt (s) from state x at time t; returns the new state.

    Local error O(dt^5), global error O(dt^4).
    """
    half = 0.5 * dt
    k1 = f(t, x)
    k2 = f(t + half, x + half * k1)
    k3 = f(t + half, x + half * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def rk4_integrate(f: Dynamics, t0: float, x0: FloatArray, dt: float, steps: int) -> FloatArray:
    """``steps`` RK4 steps of size dt from (t0, x0); returns the final state."""
    x = np.asarray(x0, dtype=float)
    for k in range(steps):
        x = rk4_step(f, t0 + k * dt, x, dt)
    return x
