"""Rest-to-rest joint moves as reference signals for the flexible-joint laws.

Two shapes of the same move from ``start`` by ``delta`` (rad per joint) between ``t0`` and
``t0 + duration`` (s):

* :class:`RectangularVelocityMove`: the velocity is a rectangle, ``delta / duration`` inside
  the move and zero outside; the position is the ramp it integrates to (a trapezoidal
  velocity profile with zero ramp time). The acceleration and higher derivatives are reported
  as zero: they are Dirac pulses at the two corners, and paper 003 (Sec. 5) omits them ("the
  higher order derivatives of the desired trajectory in (18) have to be omitted due to the
  discontinuity of the desired velocity signal"). This is the move of the paper's Fig. 4.
* :class:`C4Move`: the degree-9 profile of :func:`hvsa_control.trajectories.smoothstep9`,
  C^4 with all four derivatives consistent (what eq. 18 needs to be exact).

Both give ``Reference.q`` of shape (5, n) through :meth:`reference`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from hvsa_control.errors import ConfigError
from hvsa_control.trajectories import MOVE_ORDER, Reference, smoothstep9

FloatArray = np.ndarray

#: Shapes a study can ask for.
PROFILES = ('rectangular', 'c4')


@dataclass(frozen=True)
class _Move:
    t0: float
    duration: float
    start: FloatArray
    delta: FloatArray

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t0) and self.t0 >= 0.0):
            raise ConfigError('move.t0', f'must be finite and >= 0 s, got {self.t0!r}')
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ConfigError('move.duration', f'must be finite and > 0 s, got '
                              f'{self.duration!r}')
        start = np.atleast_1d(np.asarray(self.start, dtype=float)).reshape(-1)
        delta = np.atleast_1d(np.asarray(self.delta, dtype=float)).reshape(-1)
        if delta.size == 1 and start.size > 1:
            delta = np.full(start.size, float(delta[0]))
        if delta.size != start.size or not (np.isfinite(start).all()
                                            and np.isfinite(delta).all()):
            raise ConfigError('move.delta', f'needs {start.size} finite values (one per '
                              f'joint), got {delta.tolist()}')
        object.__setattr__(self, 'start', start)
        object.__setattr__(self, 'delta', delta)

    @property
    def n(self) -> int:
        return int(self.start.size)

    @property
    def end_time(self) -> float:
        """When the move stops, s."""
        return self.t0 + self.duration

    @property
    def goal(self) -> FloatArray:
        return self.start + self.delta

    def evaluate(self, t: float) -> FloatArray:
        """Position and four derivatives at t, shape (5, n) (a fresh array)."""
        raise NotImplementedError

    def reference(self, t: float) -> Reference:
        """The law's reference at t (no pretension, no external-torque estimate)."""
        return Reference(self.evaluate(t), np.zeros((3, 0)), np.zeros((2, self.n)))


@dataclass(frozen=True)
class RectangularVelocityMove(_Move):
    """Constant velocity ``delta / duration`` during the move, zero outside (paper 003 Fig. 4).

    Args:
        t0: start, s. duration: s. start: rad per joint. delta: rad per joint.
    """

    @property
    def velocity(self) -> FloatArray:
        """The velocity during the move, rad/s."""
        return self.delta / self.duration

    def evaluate(self, t: float) -> FloatArray:
        out = np.zeros((MOVE_ORDER + 1, self.n))
        if t <= self.t0:
            out[0] = self.start
        elif t >= self.end_time:
            out[0] = self.goal
        else:
            out[0] = self.start + self.velocity * (t - self.t0)
            out[1] = self.velocity
        return out


@dataclass(frozen=True)
class C4Move(_Move):
    """The C^4 degree-9 rest-to-rest profile (smoothstep9) over the same interval.

    Args:
        t0: start, s. duration: s. start: rad per joint. delta: rad per joint.
    """

    def evaluate(self, t: float) -> FloatArray:
        inv = 1.0 / self.duration
        s = smoothstep9((t - self.t0) * inv)
        out = np.empty((MOVE_ORDER + 1, self.n))
        for k in range(MOVE_ORDER + 1):
            out[k] = s[k] * inv ** k * self.delta
        out[0] += self.start
        return out


def make_move(profile: str, t0: float, duration: float, start: FloatArray,
              delta: FloatArray) -> RectangularVelocityMove | C4Move:
    """A move of the named shape (``rectangular`` or ``c4``)."""
    if profile == 'rectangular':
        return RectangularVelocityMove(t0, duration, start, delta)
    if profile == 'c4':
        return C4Move(t0, duration, start, delta)
    raise ConfigError('move.profile', f'unknown profile {profile!r}; allowed: {PROFILES}')
