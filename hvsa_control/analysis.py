"""Metrics of a run, computed from its bag (offline and ROS runs alike).

Definitions (paper 000, Sec. V; windows from the scenario's ``analysis`` section, which the
bag carries, or from the arguments):

* tracking error: ``q - xi1*`` over ``[t_a, t_b)``, its maximum magnitude and RMS over every
  joint (rad), and the maximum per joint;
* deflection: mean of ``q - xi1*`` over the last ``settle_window`` seconds, per joint and for
  the first joint (rad); under a torque step the I&I target gives ``tau_ext / Kp``;
* spring (tendon or joint) forces, ``effort`` of ``spring/torques``:
  at ``force_sample_time`` (N m) and the smallest over ``t > 0`` (at t = 0 the pretension
  is zero by design);
* max of the storage function V (J) of paper 003's laws, from the diagnostics;
* max |delta| (eq. 41) and max |z1| (rad) over the run, from the law's diagnostics;
* wall time and real-time factor of the control loop, when the bag records them.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from typing import Sequence

import numpy as np

from hvsa_control import topics
from hvsa_control.bagio import align, BagData

FloatArray = np.ndarray


@dataclass(frozen=True)
class Windows:
    """Where the metrics are taken."""

    tracking: tuple[float, float] = (2.0, 4.0)  # s
    settle: float = 0.5                         # s, last part of the run
    force_sample_time: float = 1.9              # s
    #: End of the run, s: samples at or after it are left out (a simulator node publishes the
    #: final state at t = duration, an offline log stops one period before). None: keep all.
    end: float | None = None


@dataclass(frozen=True)
class RunMetrics:
    """The study's metrics of one run (units in the module docstring)."""

    label: str
    law: str
    source: str
    max_tracking_error: float
    rms_tracking_error: float
    deflection: float
    tendon_force_at_sample: tuple[float, ...]
    force_sample_time: float
    min_tendon_force: float
    max_abs_delta: float
    max_abs_z1: float
    wall_time: float
    real_time_factor: float
    samples: int
    fault: str
    joint_names: tuple[str, ...] = ()
    max_tracking_error_per_joint: tuple[float, ...] = ()  # rad, in joint_names order
    deflection_per_joint: tuple[float, ...] = ()          # rad
    max_storage: float = math.nan                          # J, max of diagnostic V


def windows_from_bag(bag: BagData, fallback: Windows | None = None) -> Windows:
    """The analysis windows stored with the scenario in the bag, else ``fallback``."""
    text = bag.custom.get('hvsa.scenario_yaml')
    if text:
        scenario = json.loads(text)
        analysis = scenario.get('analysis') or {}
        if analysis:
            return Windows(tuple(analysis['tracking_window']), float(analysis['settle_window']),
                           float(analysis['force_sample_time']), float(scenario['duration']))
    return fallback or Windows()


def _diag_max(names: list[str], values: FloatArray, prefix: str, exact: bool = False) -> float:
    cols = [i for i, n in enumerate(names) if (n == prefix if exact else n.startswith(prefix))]
    if not cols or values.size == 0:
        return math.nan
    picked = values[:, cols]
    picked = picked[np.isfinite(picked)]
    return float(np.max(np.abs(picked))) if picked.size else math.nan


def compute_metrics(bag: BagData, windows: Windows | None = None) -> RunMetrics:
    """Metrics of one run from its bag."""
    windows = windows or windows_from_bag(bag)
    link = bag.topic(topics.LINK_STATE).before(windows.end)
    ref = bag.topic(topics.REFERENCE).before(windows.end)
    springs = bag.topic(topics.SPRING_STATE).before(windows.end)
    diag = bag.series.get(topics.DIAGNOSTICS)
    if diag is not None:
        diag = diag.before(windows.end)
    # Align reference and state on the stamps both carry (same control instants).
    common, i_link, i_ref = align(link, ref)
    errors = link.position[i_link] - ref.position[i_ref]         # (K, n)
    error = errors[:, 0]
    t = common
    start, end = windows.tracking
    in_track = (t >= start) & (t < end)
    track, tracks = error[in_track], errors[in_track]
    end = windows.end if windows.end is not None else (t[-1] if t.size else 0.0)
    in_settle = t >= end - windows.settle - 1e-12
    settle, settles = error[in_settle], errors[in_settle]
    forces = springs.effort
    positive_t = springs.t > 0.0
    k = springs.at(windows.force_sample_time)
    nan = math.nan
    return RunMetrics(
        label=bag.label,
        law=bag.custom.get('hvsa.law', '?'),
        source=bag.custom.get('hvsa.source', '?'),
        max_tracking_error=float(np.max(np.abs(tracks))) if track.size else nan,
        rms_tracking_error=float(np.sqrt(np.mean(tracks ** 2))) if track.size else nan,
        deflection=float(np.mean(settle)) if settle.size else nan,
        tendon_force_at_sample=tuple(float(f) for f in forces[k]),
        force_sample_time=float(springs.t[k]),
        min_tendon_force=float(np.min(forces[positive_t])) if positive_t.any() else nan,
        max_abs_delta=_diag_max(diag.names, diag.position, 'delta') if diag else nan,
        max_abs_z1=_diag_max(diag.names, diag.position, 'z1') if diag else nan,
        wall_time=float(bag.custom.get('hvsa.wall_time', 'nan')),
        real_time_factor=float(bag.custom.get('hvsa.real_time_factor', 'nan')),
        samples=int(t.size),
        fault=bag.custom.get('hvsa.fault', ''),
        joint_names=tuple(link.names),
        max_tracking_error_per_joint=tuple(float(v) for v in np.max(np.abs(tracks), axis=0))
        if track.size else (),
        deflection_per_joint=tuple(float(v) for v in np.mean(settles, axis=0))
        if settle.size else (),
        max_storage=_diag_max(diag.names, diag.position, 'V', exact=True) if diag else nan)


def _fmt(value: float, spec: str = '.3e') -> str:
    return 'n/a' if math.isnan(value) else format(value, spec)


COLUMNS = ('run', 'law', 'max |e| [2,4) s (rad)', 'RMS e (rad)', 'deflection (rad)',
           'f_t at t_s (N m)', 'min f_t (N m)', 'max |delta|', 'max |z1| (rad)',
           'wall (s)', 'RTF')


def table_rows(metrics: Sequence[RunMetrics]) -> list[list[str]]:
    rows = []
    for m in metrics:
        rows.append([
            m.label + (' (FAULT)' if m.fault else ''), m.law, _fmt(m.max_tracking_error),
            _fmt(m.rms_tracking_error), _fmt(m.deflection, '.5f'),
            ', '.join(format(f, '.4f') for f in m.tendon_force_at_sample),
            _fmt(m.min_tendon_force, '.4f'), _fmt(m.max_abs_delta), _fmt(m.max_abs_z1),
            _fmt(m.wall_time, '.2f'), _fmt(m.real_time_factor, '.2f')])
    return rows


def markdown_table(metrics: Sequence[RunMetrics], windows: Windows | None = None) -> str:
    """The comparison as a GitHub-flavoured markdown table."""
    windows = windows or Windows()
    header = [c.replace('[2,4)', f'[{windows.tracking[0]:g},{windows.tracking[1]:g})')
               .replace('t_s', f't = {windows.force_sample_time:g} s') for c in COLUMNS]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(r) + ' |' for r in table_rows(metrics)]
    return '\n'.join(lines)


def text_table(metrics: Sequence[RunMetrics], windows: Windows | None = None) -> str:
    """The comparison as an aligned plain-text table for the terminal."""
    windows = windows or Windows()
    header = [c.replace('[2,4)', f'[{windows.tracking[0]:g},{windows.tracking[1]:g})')
               .replace('t_s', f't={windows.force_sample_time:g}s') for c in COLUMNS]
    rows = [header] + table_rows(metrics)
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    out = ['  '.join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    out.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(out)
