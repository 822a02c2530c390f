"""Figures of the paper-003 studies. Each takes a result dataclass and computes nothing new."""

from __future__ import annotations

from pathlib import Path

import matplotlib
matplotlib.use('Agg')  # no display: before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402, I100
import numpy as np  # noqa: E402

from hvsa_sim.studies.p003_fig4 import Fig4Result  # noqa: E402
from hvsa_sim.studies.p003_stiffness import StiffnessResult  # noqa: E402
from hvsa_sim.studies.p003_tracking import TrackingResult  # noqa: E402

COLORS = {'state feedback': 'C0', 'PD (a)': 'C3', 'PD (b)': 'C1'}
LAW_COLORS = {'fj_pd': 'C3', 'fj_state_feedback': 'C1', 'fj_tracking': 'C0'}


def plot_fig4(result: Fig4Result, path: Path | str) -> Path:
    """Fig. 4 layout: (a) state feedback vs. PD (a), (b) state feedback vs. PD (b).

    Rows: link position error q - q_d (mrad), spring torque tau (N m), motor torque (N m).
    """
    fig, axes = plt.subplots(3, 2, figsize=(13, 10), sharex=True)
    pairs = (('state feedback', 'PD (a)'), ('state feedback', 'PD (b)'))
    t0, t1 = result.move.t0, result.move.end_time
    for column, labels in enumerate(pairs):
        for label in labels:
            run = result.run(label)
            c = COLORS.get(label, None)
            axes[0, column].plot(run.t, 1e3 * run.error, color=c, label=label)
            axes[1, column].plot(run.t, run.spring_torque, color=c, label=label)
            axes[2, column].plot(run.t, run.motor_torque, color=c, lw=0.8, label=label)
        axes[0, column].set_title(f'Fig. 4({"ab"[column]}): {labels[0]} vs. {labels[1]}')
        for ax in axes[:, column]:
            ax.axvspan(t0, t1, color='0.9', zorder=0)
            ax.grid(True, alpha=0.3)
            ax.legend(loc='upper right', fontsize=8)
        axes[2, column].set_xlabel('t (s)')
    axes[0, 0].set_ylabel('q - q_d (mrad)')
    axes[1, 0].set_ylabel('spring torque tau (N m)')
    axes[2, 0].set_ylabel('motor torque tau_m (N m)')
    fig.suptitle(f'Paper 003, Sec. 5: LWR III joint 2, {result.profile.replace("_", "-")} move of '
                 f'{float(result.move.delta[0]):g} rad in {result.move.duration:g} s '
                 f'(shaded); control {1e3 * result.control_period:g} ms')
    fig.tight_layout()
    return _save(fig, path)


def plot_fig4_modes(result: Fig4Result, path: Path | str) -> Path:
    """Modes of the spring torque after the move (matrix pencil) on the eigenvalues of the
    linearised loop (continuous and sampled), in the complex plane."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    for run in result.runs:
        m = run.metrics
        c = COLORS.get(run.row.label, None)
        for ax in axes:
            ax.plot(m.eigenvalues.real, m.eigenvalues.imag, 'x', color=c, ms=9,
                    label=f'{run.row.label}: eig(A - B F), continuous')
            ax.plot(m.sampled_eigenvalues.real, m.sampled_eigenvalues.imag, '+', color=c,
                    ms=12, label=f'{run.row.label}: sampled (ZOH)')
            fitted = np.array([mode.eigenvalue for mode in m.fit.modes])
            ax.plot(fitted.real, fitted.imag, 'o', mfc='none', color=c, ms=11,
                    label=f'{run.row.label}: fitted to tau(t)')
            ax.plot(fitted.real, -fitted.imag, 'o', mfc='none', color=c, ms=11)
    axes[0].set_title('closed-loop modes: eigenvalues (x, +) and fit of the torque (o)')
    axes[1].set_title('zoom on the oscillations')
    lowest = min(min(run.metrics.eigenvalues.real) for run in result.runs)
    axes[0].set_xlim(1.1 * lowest, 5.0)
    axes[1].set_xlim(-40.0, 0.0)
    axes[1].set_ylim(0.0, 100.0)
    for ax in axes:
        ax.set_xlabel('Re lambda (1/s)')
        ax.set_ylabel('Im lambda (rad/s)')
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, ncol=3, loc='lower center')
    fig.tight_layout(rect=(0.0, 0.12, 1.0, 1.0))
    return _save(fig, path)


def plot_stiffness(result: StiffnessResult, path: Path | str) -> Path:
    """Per configuration: relative error norms, and K_jj / K_qd,jj of both laws per joint."""
    names = [c.name for c in result.configurations]
    x = np.arange(len(names))
    fig, (ax_err, ax_diag) = plt.subplots(2, 1, figsize=(12, 9))
    floor = 1e-16
    ax_err.semilogy(x, [max(c.error_impedance, floor) for c in result.configurations], 'o-',
                    color='C0', label='law 4 (fj_impedance) vs. K_qd')
    ax_err.semilogy(x, [c.error_pd for c in result.configurations], 's-', color='C3',
                    label='law 1 (fj_pd) vs. K_qd')
    ax_err.semilogy(x, [max(c.error_pd_eq20, floor) for c in result.configurations], 'd--',
                    color='C3', label='law 1 (fj_pd) vs. eq. (20)')
    for sim in result.simulated:
        i = names.index(sim.configuration)
        ax_err.semilogy([i], [max(sim.error, floor)], '*', ms=13,
                        color='C0' if sim.law == 'fj_impedance' else 'C3',
                        label=f'{sim.law}: by simulation to rest' if i == names.index(
                            result.simulated[0].configuration) else None)
    ax_err.axhline(0.01, color='k', ls=':', lw=1, label='1 %')
    ax_err.set_xticks(x, names)
    ax_err.set_ylabel('||K_meas - K_expected||_F / ||K_expected||_F')
    ax_err.set_title('Link-side stiffness d tau_ext / dq under gravity (Panda)')
    ax_err.grid(True, alpha=0.3)
    ax_err.legend(fontsize=8, ncol=2)
    k_qd = np.diag(result.k_qd)
    width = 0.8 / len(names)
    for i, c in enumerate(result.configurations):
        joints = np.arange(k_qd.size) + (i - 0.5 * (len(names) - 1)) * width
        ax_diag.bar(joints, np.diag(c.k_pd) / k_qd - 1.0, width, label=c.name)
        ax_diag.plot(joints, np.diag(c.k_impedance) / k_qd - 1.0, 'k_', ms=6)
    ax_diag.axhline(0.0, color='k', lw=0.8)
    ax_diag.set_xticks(np.arange(k_qd.size), [f'joint {j + 1}' for j in range(k_qd.size)])
    ax_diag.set_ylabel('K_jj / K_qd,jj - 1')
    ax_diag.set_title('diagonal: law 1 (bars, one per configuration); law 4 (black marks, 0)')
    ax_diag.grid(True, alpha=0.3)
    ax_diag.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    return _save(fig, path)


def plot_tracking(result: TrackingResult, path: Path | str) -> Path:
    """The reference and |q_j - q_d,j| of each law per joint (log scale)."""
    n = len(result.joint_names)
    fig, axes = plt.subplots(n + 1, 1, figsize=(11, 2.0 * (n + 1)), sharex=True)
    for j, name in enumerate(result.joint_names):
        axes[0].plot(result.t, result.q_des[:, j], label=name)
    axes[0].set_ylabel('q_d (rad)')
    axes[0].legend(fontsize=7, ncol=7, loc='lower center', bbox_to_anchor=(0.5, 1.0))
    fig.suptitle('Panda under gravity: C^4 joint motion, laws 1-3 of paper 003')
    for run in result.runs:
        for j in range(n):
            axes[j + 1].semilogy(run.t, np.maximum(np.abs(run.error[:, j]), 1e-12),
                                 color=LAW_COLORS.get(run.law, None), lw=0.8, label=run.law)
    for j, name in enumerate(result.joint_names):
        axes[j + 1].set_ylabel(f'|e| {name.replace("panda_", "")} (rad)', fontsize=8)
        axes[j + 1].set_ylim(1e-9, 1.0)
        axes[j + 1].grid(True, alpha=0.3)
    axes[1].legend(fontsize=7, ncol=3, loc='upper right')
    axes[-1].set_xlabel('t (s)')
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path | str) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
