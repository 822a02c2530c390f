"""Figures of runs, after paper 000 Figs. 4-8. Takes bags already read; computes nothing new."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib
matplotlib.use('Agg')  # no display: before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402, I100

from hvsa_control import topics  # noqa: E402
from hvsa_control.bagio import align, BagData  # noqa: E402


def plot_runs(bags: Sequence[BagData], path: Path | str, title: str = '') -> Path:
    """Overlay runs in one PNG with six panels.

    Panels: references (desired link position, pretension, external torque); link and motor
    positions; link tracking error q - xi1*; motor displacement P^T xi1* - theta (paper 000,
    footnote 3, for P = [1, -1]); motor torques u; off-manifold coordinates z1.
    """
    fig, axes = plt.subplots(6, 1, figsize=(10, 17), sharex=True)
    ax_ref, ax_pos, ax_err, ax_mot, ax_u, ax_z = axes
    ax_ref2 = ax_ref.twinx()
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for i, bag in enumerate(bags):
        c = colors[i % len(colors)]
        label = bag.label
        link = bag.topic(topics.LINK_STATE)
        motor = bag.topic(topics.MOTOR_STATE)
        ref = bag.topic(topics.REFERENCE)
        if i == 0:
            ax_ref.plot(ref.t, ref.position[:, 0], 'k-', label='xi1* (rad)')
            if topics.PRETENSION in bag.series:
                pre = bag.topic(topics.PRETENSION)
                # A recorded graph has the commands only (not the ramps): steps.
                t_end = max(ref.t[-1], pre.t[-1])
                ax_ref2.step(list(pre.t) + [t_end], list(pre.data[:, 0]) + [pre.data[-1, 0]],
                             'C1--', where='post', label='w_n (N m)')
            if topics.EXTERNAL_TORQUE in bag.series:
                tau = bag.topic(topics.EXTERNAL_TORQUE)
                t_end = max(ref.t[-1], tau.t[-1])
                ax_ref2.step([0.0] + list(tau.t) + [t_end],
                             [0.0] + list(tau.effort[:, 0]) + [tau.effort[-1, 0]], 'C2:',
                             where='post', label='tau_ext (N m)')
        ax_pos.plot(link.t, link.position[:, 0], color=c, label=f'{label}: q')
        for j in range(motor.position.shape[1]):
            ax_pos.plot(motor.t, motor.position[:, j], color=c, ls='--', lw=0.8,
                        label=f'{label}: theta_{j + 1}' if j == 0 else None)
        t, i_link, i_ref = align(link, ref)
        ax_err.plot(t, link.position[i_link, 0] - ref.position[i_ref, 0], color=c,
                    label=label)
        t, i_motor, i_ref = align(motor, ref)
        for j in range(motor.position.shape[1]):
            sign = 1.0 if j == 0 else -1.0  # P^T xi1* for P = [1, -1]
            ax_mot.plot(t, sign * ref.position[i_ref, 0] - motor.position[i_motor, j],
                        color=c, ls='-' if j == 0 else '--', lw=0.8,
                        label=f'{label}: motor {j + 1}')
        command = bag.series.get(topics.TORQUE_COMMAND, motor)
        for j in range(command.effort.shape[1]):
            ax_u.plot(command.t, command.effort[:, j], color=c, ls='-' if j == 0 else '--',
                      lw=0.8, label=f'{label}: u_{j + 1}')
        diag = bag.series.get(topics.DIAGNOSTICS)
        if diag is not None:
            for j, name in enumerate(diag.names):
                if name.startswith('z1'):
                    ax_z.plot(diag.t, diag.position[:, j], color=c,
                              ls='-' if name.endswith('[0]') else '--', lw=0.8,
                              label=f'{label}: {name}')
    ax_ref.set_ylabel('xi1* (rad)')
    ax_ref2.set_ylabel('w_n, tau_ext (N m)')
    ax_pos.set_ylabel('position (rad)')
    ax_err.set_ylabel('q - xi1* (rad)')
    ax_mot.set_ylabel('P^T xi1* - theta (rad)')
    ax_u.set_ylabel('u (N m)')
    ax_z.set_ylabel('z1 (rad)')
    ax_z.set_xlabel('t (s)')
    lines = ax_ref.get_legend_handles_labels()
    lines2 = ax_ref2.get_legend_handles_labels()
    ax_ref.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc='upper left', fontsize=7)
    for ax in axes[1:]:
        ax.legend(loc='upper left', fontsize=7, ncol=2)
        ax.grid(True, alpha=0.3)
    ax_err.set_yscale('symlog', linthresh=1e-5)
    ax_z.set_yscale('symlog', linthresh=1e-6)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
