"""The offline closed loop: plant, law and reference timeline in one process.

The simulator owns time. Each control period the law sees the state sampled at t and the
reference at t; its command is held (zero-order hold) for the control period, over which the
plant is integrated with fixed-step RK4 at ``dt``. The actual external torque acts on the
plant at the RK4 stage times; the law gets it (and its derivative) at the sample instants, as
an ideal external-torque estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import shutil
import time
from typing import Callable

import numpy as np

from hvsa_control import topics
from hvsa_control.bagio import BagError, RunBagWriter
from hvsa_control.errors import LawDomainError
from hvsa_sim.scenario import Scenario
from hvsa_sim.simulator import PlantFault

FloatArray = np.ndarray
Progress = Callable[[float], None]


@dataclass
class RunLog:
    """Everything one run produced, sampled every ``record_every`` control periods.

    Attributes (K samples):
        t: sample times, s.
        state: (K, 2n + 2m) stacked q, qd, theta, theta_d.
        command: (K, m) motor torques the law computed at that sample, N m.
        applied: (K, m) motor torques applied over the control period that ended there, N m
            (what the simulator reports as motor effort; zero at t = 0).
        diagnostics: (K, d) law diagnostics, names in ``diagnostic_names``.
        reference: (K, 3, n) desired link position, velocity, acceleration.
        pretension: (K, p) w_n, N m.
        external_torque: (K, n) actual external link torque, N m.
        elongation, force: (K, m) tendon elongation (rad) and force (N m).
        link_torque: (K, n) spring torque on the link, N m.
        wall_time: seconds the control loop took (recording excluded).
        fault: why the run stopped early, or None.
    """

    scenario: Scenario
    t: FloatArray
    state: FloatArray
    command: FloatArray
    applied: FloatArray
    diagnostics: FloatArray
    diagnostic_names: tuple[str, ...]
    reference: FloatArray
    pretension: FloatArray
    external_torque: FloatArray
    elongation: FloatArray
    force: FloatArray
    link_torque: FloatArray
    wall_time: float
    fault: str | None = None

    @property
    def simulated_time(self) -> float:
        return float(self.t[-1] + self.scenario.control_period) if self.t.size else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second of the control loop."""
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float('inf')


def simulate(scenario: Scenario, progress: Progress | None = None) -> RunLog:
    """Run the closed loop of a validated scenario.

    Args:
        scenario: the run.
        progress: called with the fraction done, about every 5 %.

    Returns:
        The log; if the law met a state it cannot handle, or the plant left its physical
        range (:class:`~hvsa_sim.simulator.PlantFault`: not finite, or beyond the simulator's
        :class:`~hvsa_sim.simulator.StateLimits`), ``fault`` says so and the log ends at the
        last good sample.
    """
    sim = scenario.build_simulator()
    sim.set_names(scenario.plant.joint_names, scenario.plant.motor_names,
                  scenario.plant.tendon_names)
    controller = scenario.build_controller()
    plant = sim.plant
    law = controller.law
    n, m = plant.n, plant.m
    steps, every = scenario.control_steps, scenario.record_every
    samples = (steps + every - 1) // every
    names = law.diagnostic_names
    t_log = np.zeros(samples)
    state_log = np.zeros((samples, plant.state_size))
    command_log = np.zeros((samples, m))
    applied_log = np.zeros((samples, m))
    diag_log = np.zeros((samples, len(names)))
    ref_log = np.zeros((samples, 3, n))
    pre_log = np.zeros((samples, controller.model.n_pretension))
    tau_log = np.zeros((samples, n))
    fault = None
    recorded = 0
    report_every = max(1, steps // 20)
    start = time.perf_counter()
    for k in range(steps):
        t = sim.now
        record = k % every == 0
        try:
            command, reference = controller.compute(t, sim.measured(), record)
        except LawDomainError as exc:
            fault = f'law {law.name!r} stopped at t = {t:.6f} s: {exc}'
            break
        if record:
            i = recorded
            t_log[i] = t
            state_log[i] = sim.x
            command_log[i] = command.u
            applied_log[i] = sim.applied
            diag_log[i] = command.diagnostics
            ref_log[i] = reference.q[:3]
            pre_log[i] = reference.pretension[0]
            tau_log[i] = sim.tau_at(t)
            recorded += 1
        try:
            sim.advance(command.u)
        except PlantFault as exc:
            fault = str(exc)
            break
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    wall = time.perf_counter() - start
    if progress is not None and fault is None:
        progress(1.0)
    sl = slice(0, recorded)
    outputs = [plant.outputs(xi) for xi in state_log[sl]]
    return RunLog(
        scenario=scenario, t=t_log[sl], state=state_log[sl], command=command_log[sl],
        applied=applied_log[sl],
        diagnostics=diag_log[sl], diagnostic_names=names, reference=ref_log[sl],
        pretension=pre_log[sl], external_torque=tau_log[sl],
        elongation=np.array([o.elongation for o in outputs]).reshape(recorded, m),
        force=np.array([o.force for o in outputs]).reshape(recorded, m),
        link_torque=np.array([o.link_torque for o in outputs]).reshape(recorded, n),
        wall_time=wall, fault=fault)


def write_bag(log: RunLog, path: Path | str, storage: str = 'mcap',
              namespace: str = topics.DEFAULT_NAMESPACE) -> Path:
    """Write a run as a rosbag2 bag with the topics and types the ROS nodes publish.

    The bag is first written next to ``path`` and renamed into place when complete, so a
    failure leaves no partial bag behind.
    """
    path = Path(path)
    if path.exists():
        raise BagError(f'bag directory {path} exists already; choose a new one')
    scenario = log.scenario
    plant = scenario.plant
    n = len(plant.joint_names)
    staging = path.with_name(f'.{path.name}.partial')
    if staging.exists():
        shutil.rmtree(staging)
    try:
        with RunBagWriter(staging, storage, namespace) as bag:
            bag.set_custom('hvsa.scenario', scenario.name)
            bag.set_custom('hvsa.law', scenario.controller.law)
            bag.set_custom('hvsa.source', 'offline')
            bag.set_custom('hvsa.wall_time', repr(log.wall_time))
            bag.set_custom('hvsa.real_time_factor', repr(log.real_time_factor))
            bag.set_custom('hvsa.fault', log.fault or '')
            bag.set_custom('hvsa.scenario_yaml', json.dumps(scenario.to_mapping()))
            for i, t in enumerate(log.t):
                x = log.state[i]
                q, qd = x[:n], x[n:2 * n]
                theta, theta_d = x[2 * n:2 * n + len(plant.motor_names)], x[
                    2 * n + len(plant.motor_names):]
                bag.joint_state(topics.LINK_STATE, t, plant.joint_names, q, qd,
                                log.link_torque[i])
                bag.joint_state(topics.MOTOR_STATE, t, plant.motor_names, theta, theta_d,
                                log.applied[i])
                bag.joint_state(topics.SPRING_STATE, t, plant.tendon_names, log.elongation[i],
                                None, log.force[i])
                bag.joint_state(topics.TORQUE_COMMAND, t, plant.motor_names, None, None,
                                log.command[i])
                ref = log.reference[i]
                bag.joint_state(topics.REFERENCE, t, plant.joint_names, ref[0], ref[1], ref[2])
                bag.float_array(topics.PRETENSION, t, log.pretension[i])
                bag.joint_state(topics.EXTERNAL_TORQUE, t, plant.joint_names, None, None,
                                log.external_torque[i])
                bag.joint_state(topics.DIAGNOSTICS, t, log.diagnostic_names,
                                log.diagnostics[i])
        staging.rename(path)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return path
