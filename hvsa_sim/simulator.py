"""The simulator side of a run, independent of ROS: plant, state, time and disturbances.

The simulator owns time (integer nanoseconds, :mod:`hvsa_control.clock`) and the integrator.
``advance(u)`` holds the command for one control period and integrates the plant over it with
fixed-step RK4. The offline runner and the ``hvsa_sim`` node both use this class.
"""

from __future__ import annotations

import numpy as np

from hvsa_control.clock import seconds
from hvsa_control.errors import InputError
from hvsa_control.laws.base import MeasuredState
from hvsa_control.trajectories import Channel, Values
from hvsa_sim.integrator import rk4_step
from hvsa_sim.plants import AntagonisticJointPlant, PlantOutputs

FloatArray = np.ndarray


class Simulator:
    """Plant state advanced one control period at a time.

    Args:
        plant: the plant.
        x0: initial stacked state.
        dt_ns: integration step, ns.
        period_ns: control period, ns (a multiple of dt_ns).
    """

    def __init__(self, plant: AntagonisticJointPlant, x0: FloatArray, dt_ns: int,
                 period_ns: int) -> None:
        if period_ns % dt_ns:
            raise ValueError('the control period must be a multiple of dt')
        self.plant = plant
        self.x = np.asarray(x0, dtype=float).copy()
        self.k = 0
        self.dt_ns = dt_ns
        self.period_ns = period_ns
        self._dt = seconds(dt_ns)
        self._substeps = period_ns // dt_ns
        self.external_torque = Channel(np.zeros(plant.n), 1)
        self.applied = np.zeros(plant.m)
        self._tau_cache: dict[float, FloatArray] = {}

    @property
    def now_ns(self) -> int:
        return self.k * self.period_ns

    @property
    def now(self) -> float:
        """Time of the current state, s."""
        return seconds(self.k * self.period_ns)

    def measured(self) -> MeasuredState:
        """Views of the current state (valid until the next :meth:`advance`)."""
        return self.plant.unpack(self.x)

    def outputs(self) -> PlantOutputs:
        return self.plant.outputs(self.x)

    def tau_at(self, t: float) -> FloatArray:
        """External link torque acting at time t, N m."""
        # RK4 stages of consecutive steps share times; keep the last few values.
        value = self._tau_cache.get(t)
        if value is None:
            if len(self._tau_cache) > 4:
                self._tau_cache.clear()
            value = self._tau_cache[t] = self.external_torque.evaluate(t)[0].copy()
        return value

    def set_external_torque(self, start: float, time_constant: float,
                            value: Values) -> None:
        """Step the external link torque to ``value`` (N m) at ``start`` (s) through a
        first-order lag of ``time_constant`` (s); a start in the past means now."""
        arr = np.asarray(value, dtype=float).reshape(-1)
        if arr.size != self.plant.n or not np.isfinite(arr).all():
            raise InputError(f'external torque needs {self.plant.n} finite value(s), got '
                             f'{arr.tolist()}')
        if not time_constant >= 0.0:
            raise InputError(f'time constant must be >= 0 s, got {time_constant}')
        self.external_torque.add_step_to(max(start, self.now), time_constant, arr)
        self._tau_cache.clear()

    def advance(self, u: FloatArray) -> None:
        """Hold motor torques u (N m) for one control period and integrate."""
        self.applied = np.array(u, dtype=float)
        t = self.now
        dynamics = self.plant.dynamics(self.applied, self.tau_at)
        x = self.x
        dt = self._dt
        for j in range(self._substeps):
            x = rk4_step(dynamics, t + j * dt, x, dt)
        self.x = x
        self.k += 1
