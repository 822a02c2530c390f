"""Conversions and QoS shared by the hvsa nodes (the only layer that knows message types).

QoS of the hvsa topics (documented in the README):

* state, command, reference, diagnostics (``STREAM``): reliable, volatile, keep-last 100. A
  lockstep run must not lose a sample, and a reader that falls behind by more than 100 samples
  (0.1 s at 1 kHz) gets the newest ones.
* setpoints (``SETPOINT``: trajectory, pretension, external_torque): reliable, volatile,
  keep-last 10. Volatile on purpose: a restarted controller must not replay an old trajectory.
  ``hvsa_cmd`` waits until the subscribers are matched before it publishes.
* ``/clock`` (``CLOCK``): reliable, keep-last 1; it matches the best-effort reader of rclpy's
  time source as well as reliable ones.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

from builtin_interfaces.msg import Time
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from hvsa_control.clock import join, split
from hvsa_control.errors import HvsaError, InputError

FloatArray = np.ndarray

STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
SETPOINT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def stamp(ns: int) -> Time:
    sec, nanosec = split(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(time_msg: Time) -> int:
    return join(time_msg.sec, time_msg.nanosec)


def joint_state(ns: int, names: Sequence[str], position: FloatArray | None = None,
                velocity: FloatArray | None = None,
                effort: FloatArray | None = None) -> JointState:
    """A JointState stamped ``ns`` nanoseconds (simulated time)."""
    msg = JointState()
    msg.header.stamp = stamp(ns)
    msg.name = list(names)
    if position is not None:
        msg.position = position.tolist()
    if velocity is not None:
        msg.velocity = velocity.tolist()
    if effort is not None:
        msg.effort = effort.tolist()
    return msg


class NameOrder:
    """Maps a message's name list onto the configured order, caching the last mapping.

    Args:
        expected: names in the model's order.
        what: what the names are, for error messages (e.g. 'motor').
    """

    def __init__(self, expected: Sequence[str], what: str) -> None:
        self.expected = list(expected)
        self.what = what
        self._last_names: list[str] | None = None
        self._index: list[int] | None = None

    def index(self, names: Sequence[str]) -> list[int] | None:
        """Indices into the message arrays (None when the order already matches)."""
        names = list(names)
        if names == self._last_names:
            return self._index
        if names == self.expected:
            index = None
        elif sorted(names) == sorted(self.expected) and len(set(names)) == len(names):
            index = [names.index(n) for n in self.expected]
        else:
            raise InputError(f'{self.what} names {names} do not match the configured '
                             f'{self.expected}')
        self._last_names, self._index = names, index
        return index

    def field(self, values: Sequence[float], index: list[int] | None, field: str) -> FloatArray:
        """One field of the message as an array in the model's order, checked."""
        arr = np.asarray(values, dtype=float)
        if arr.shape != (len(self.expected),):
            raise InputError(f'{self.what} {field} needs {len(self.expected)} values, got '
                             f'{arr.size}')
        if not np.isfinite(arr).all():
            raise InputError(f'{self.what} {field} must be finite, got {arr.tolist()}')
        return arr if index is None else arr[index]


def set_fifo_priority(priority: int, logger: Any) -> bool:
    """Put every thread of this process, and those it creates later, under SCHED_FIFO.

    The middleware's receive threads exist already when a node reads its parameters, so each
    thread listed in /proc/self/task is switched, not only the calling one.
    """
    try:
        tasks = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tasks = [0]
    try:
        for tid in tasks:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        logger.warning(f'realtime_priority {priority}: cannot switch to SCHED_FIFO ({exc}); '
                       'running with normal scheduling (needs root or CAP_SYS_NICE)')
        return False
    logger.info(f'running under SCHED_FIFO, priority {priority} ({len(tasks)} threads)')
    return True


def float_range(low: float, high: float) -> list[FloatingPointRange]:
    """A ParameterDescriptor range [low, high] that rclpy enforces."""
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


def int_range(low: int, high: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=low, to_value=high, step=1)]


def declare(node: Any, name: str, default: Any, description: str, read_only: bool = False,
            limits: list[FloatingPointRange] | None = None,
            int_limits: list[IntegerRange] | None = None) -> Any:
    """Declare a parameter with a descriptor and return its value (an override if given).

    Raises:
        HvsaError: the given value has the wrong type or is out of range (names the parameter).
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only,
                                     floating_point_range=limits or [],
                                     integer_range=int_limits or [])
    try:
        return node.declare_parameter(name, default, descriptor).value
    except Exception as exc:  # noqa: BLE001  (rclpy raises several types for bad values)
        raise HvsaError(f'{name}: {exc}') from None


def make_executor() -> Any:
    """rclpy's EventsExecutor (about 3x less CPU per message here), else the default one.

    Spin it with ``spin_once`` in a loop: its ``spin()`` delivered no callbacks here.
    """
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except Exception:  # noqa: BLE001  (an rclpy build without it)
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
