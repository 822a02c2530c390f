"""The controller side of a run, independent of ROS: a law plus its reference generator.

The offline runner and the ``hvsa_controller`` node both drive this class, so the same
commands give the same references and the same motor commands. Input checking lives here:
a refused setpoint raises :class:`~hvsa_control.errors.InputError`, is counted, and leaves the
last valid reference in force.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from hvsa_control.antagonistic import AntagonisticJointModel
from hvsa_control.errors import InputError
from hvsa_control.laws.base import Command, Law, MeasuredState
from hvsa_control.reference import ReferenceGenerator, Waypoint
from hvsa_control.trajectories import Reference

FloatArray = np.ndarray


@dataclass
class InputCounters:
    """How many inputs of each kind were accepted and refused."""

    accepted: dict[str, int] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=dict)
    last_refusal: str = ''

    def count(self, kind: str, ok: bool, reason: str = '') -> None:
        table = self.accepted if ok else self.refused
        table[kind] = table.get(kind, 0) + 1
        if not ok:
            self.last_refusal = f'{kind}: {reason}'

    @property
    def total_refused(self) -> int:
        return sum(self.refused.values())


def reorder(names: Sequence[str], expected: Sequence[str], what: str) -> list[int]:
    """Indices that put ``names`` into the order of ``expected``; InputError if they differ."""
    if sorted(names) != sorted(expected) or len(set(names)) != len(names):
        raise InputError(f'{what} names {list(names)} do not match the configured '
                         f'{list(expected)}')
    return [list(names).index(n) for n in expected]


class Controller:
    """A control law with its references.

    Args:
        law: the law (built with the controller's model).
        model: the controller's model.
        joint_names: link joint names, in the model's order.
        initial_position: link position held before any trajectory, rad.
        pretension_ramp: default ramp time of a pretension change, s.
        torque_time_constant: default filter time constant of external-torque steps, s.
    """

    def __init__(self, law: Law, model: AntagonisticJointModel, joint_names: Sequence[str],
                 initial_position: FloatArray, pretension_ramp: float = 1.0,
                 torque_time_constant: float = 0.0) -> None:
        self.law = law
        self.model = model
        self.joint_names = list(joint_names)
        self.reference = ReferenceGenerator(model, initial_position)
        self.pretension_ramp = pretension_ramp
        self.torque_time_constant = torque_time_constant
        self.counters = InputCounters()

    def _apply(self, kind: str, action) -> None:  # type: ignore[no-untyped-def]
        try:
            action()
        except InputError as exc:
            self.counters.count(kind, False, str(exc))
            raise
        self.counters.count(kind, True)

    def set_trajectory(self, now: float, start: float, names: Sequence[str],
                       waypoints: Sequence[Waypoint]) -> None:
        """A trajectory starting at ``max(start, now)`` (s) through the waypoints.

        Waypoint vectors are given in the order of ``names`` and reordered to the model's.
        """
        def action() -> None:
            order = reorder(names, self.joint_names, 'trajectory joint')
            ordered = [Waypoint(w.time, _pick(w.position, order),
                                _pick_optional(w.velocity, order),
                                _pick_optional(w.acceleration, order)) for w in waypoints]
            self.reference.set_trajectory(max(start, now), ordered, check_from=now)
        self._apply('trajectory', action)

    def set_pretension(self, now: float, value: Sequence[float],
                       ramp: float | None = None) -> None:
        """Ramp the pretension to ``value`` (N m) from ``now`` (s)."""
        self._apply('pretension', lambda: self.reference.set_pretension(
            now, self.pretension_ramp if ramp is None else ramp, value))

    def set_external_torque(self, now: float, start: float, names: Sequence[str],
                            value: Sequence[float], time_constant: float | None = None) -> None:
        """Step the external-torque estimate (N m) at ``max(start, now)`` (s)."""
        def action() -> None:
            order = reorder(names, self.joint_names, 'external torque joint')
            self.reference.set_external_torque(
                max(start, now), self.torque_time_constant if time_constant is None
                else time_constant, _pick(value, order))
        self._apply('external_torque', action)

    def compute(self, t: float, state: MeasuredState, diagnostics: bool = True
                ) -> tuple[Command, Reference]:
        """The law's command at time t (s) and the reference it used."""
        reference = self.reference.evaluate(t)
        return self.law.compute(t, state, reference, diagnostics), reference


def _pick_optional(values: object, order: list[int]) -> FloatArray | None:
    return None if values is None else _pick(values, order)


def _pick(values: object, order: list[int]) -> FloatArray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != len(order):
        raise InputError(f'needs {len(order)} values (one per joint), got {arr.size}')
    return arr[order]
