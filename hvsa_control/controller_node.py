"""``hvsa_controller``: a registered control law as a ROS 2 node (an adapter over Controller).

Subscribes (relative names; QoS in :mod:`hvsa_control.ros_io`):

* ``link/joint_states`` and ``motor/joint_states``: the law runs once both have arrived with the
  same stamp, and its command carries that stamp;
* ``trajectory`` (trajectory_msgs/JointTrajectory): desired link positions. header.stamp is the
  start (zero or past: now); points need positions, strictly increasing time_from_start,
  optional velocities / accelerations, and must end at rest. The reference is a C^4 spline that
  leaves from the current reference without a jump (:mod:`hvsa_control.reference`);
* ``pretension`` (std_msgs/Float64MultiArray, one value per null-space direction: one for the
  antagonistic joint), ramped over ``pretension_ramp_time``;
* ``external_torque`` (JointState effort per link joint, stamped like ``trajectory``): the
  external-torque estimate for laws that use it, filtered with
  ``external_torque_time_constant``.

Publishes ``motor/torque_command`` for every state, and ``reference`` and
``controller/diagnostics`` every ``diagnostics_period``. The diagnostics carry the law's named
values plus the input counters (``refused_inputs``, ``refused_states``, ``saturated``). Each
refused setpoint also goes out as a std_msgs/String on ``controller/refusals`` with its reason
(``hvsa_cmd`` reports it).

Every input is checked before use (names and sizes against the configured robot, finite
values, increasing times, a pretension and motion that keep the tendons pulling); a refused
one is logged with its reason and counted, and the last valid reference stays in force. With
``use_sim_time`` the node commands nothing until simulated time has started (a /clock message
arrived).

Delivery: with ``confirm_delivery`` (read-only, default false) the command, reference and
diagnostics writers are ``GATED`` (reliable, transient-local, keep-last 1000) and never let a
sample leave their history before every reliable reader has acknowledged it: the node waits for
the acknowledgements about once per 500 to 1000 messages (about 5 ms each; ``AckGate`` in
:mod:`hvsa_control.ros_io`). Recorded lockstep runs set it, so the recorder gets every sample
even when it falls behind; in realtime it stays false, because a wait would delay commands.

Parameters: ``scenario`` and ``law`` (read-only) select the robot, the controller model and the
law; ``gains.<name>`` hold the law's gains (scalar, diagonal or row-major matrix as a double
array) and may change at runtime, unless the new law would be invalid or would change the
motor torque at the current state by more than ``max_gain_change_jump`` N m at once.

Exit codes: 0 on shutdown, 2 when a parameter or the scenario is refused (nothing starts).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from hvsa_control import topics
from hvsa_control.clock import nanoseconds, seconds
from hvsa_control.errors import ConfigError, HvsaError, InputError, LawDomainError
from hvsa_control.laws import law_entry
from hvsa_control.laws.base import MeasuredState
from hvsa_control.reference import Waypoint
from hvsa_control.ros_io import CLOCK, declare, float_range, GatedPublisher, joint_state
from hvsa_control.ros_io import make_executor, NameOrder, set_fifo_priority
from hvsa_control.ros_io import SETPOINT, stamp_ns, STREAM


def _gain_value(value: Any) -> Any:
    """A gain as a ROS parameter value: bool, or a flat double array."""
    if isinstance(value, bool):
        return value
    return [float(v) for v in np.asarray(value, dtype=float).reshape(-1)]


def _gain_from_param(value: Any, size: int) -> Any:
    """Back from a flat array: 1 -> scalar, size -> diagonal, size^2 -> row-major matrix."""
    if isinstance(value, bool):
        return value
    arr = np.asarray(value, dtype=float)
    if arr.size == size * size and size > 1:
        return arr.reshape(size, size).tolist()
    if arr.size == 1:
        return float(arr[0])
    return arr.tolist()


class ControllerNode(Node):
    """The controller node. Raises HvsaError (exit 2) on a refused configuration."""

    def __init__(self) -> None:
        super().__init__(topics.CONTROLLER_NODE)
        name = self._declare('scenario', 'antagonistic_ii',
                             'shipped scenario name or path of a scenario file', read_only=True)
        base = _load(name)
        law_name = self._declare('law', base.controller.law, 'registered law to run',
                                 read_only=True)
        self.entry = _entry(law_name)
        gains = dict(base.controller.gains) if law_name == base.controller.law else {}
        defaults = {f.name: gains.get(f.name, f.default)
                    for f in dataclasses.fields(self.entry.gains_type)}
        self.gain_params: dict[str, Any] = {}
        for key, default in defaults.items():
            self.gain_params[key] = self._declare(
                f'gains.{key}', _gain_value(default),
                f'gain {key} of law {law_name} (scalar, diagonal or row-major matrix)')
        self.scenario = base
        self.model = base.controller_model()
        self.controller = base.build_controller(with_timeline=False)
        self.controller.law = self._build_law(self.gain_params)
        ramp = next((e.pretension.ramp for e in sorted(base.timeline, key=lambda e: e.at)
                     if e.pretension is not None), 1.0)
        tc = next((e.external_torque.time_constant for e in sorted(
            base.timeline, key=lambda e: e.at) if e.external_torque is not None), 0.0)
        self.controller.pretension_ramp = self._declare(
            'pretension_ramp_time', ramp, 's; ramp of a pretension change',
            limits=float_range(1e-3, 600.0))
        self.controller.torque_time_constant = self._declare(
            'external_torque_time_constant', tc, 's; filter of external-torque steps',
            limits=float_range(0.0, 10.0))
        self.torque_limit = self._declare(
            'torque_limit', 0.0, 'N m; |command| is clipped to this (0: no limit)',
            limits=float_range(0.0, 1e5))
        self.max_jump = self._declare(
            'max_gain_change_jump', 1.0, 'N m; a gain change that moves the command by more '
            'than this at the current state is refused', limits=float_range(0.0, 1e5))
        self.priority = self._declare(
            'realtime_priority', 0, 'SCHED_FIFO priority of the process (1-99; 0: normal '
            'scheduling); needs CAP_SYS_NICE or root', read_only=True)
        if self.priority:
            set_fifo_priority(int(self.priority), self.get_logger())
        period = self._declare('diagnostics_period', base.record_period or base.control_period,
                               's; period of reference and diagnostics', read_only=True,
                               limits=float_range(1e-6, 10.0))
        self.diag_period_ns = nanoseconds('diagnostics_period', period)
        self.add_on_set_parameters_callback(self._on_set)

        plant = base.plant
        self.link_order = NameOrder(plant.joint_names, 'link joint')
        self.motor_order = NameOrder(plant.motor_names, 'motor')
        self.joint_names, self.motor_names = list(plant.joint_names), list(plant.motor_names)
        self.n, self.m = len(self.joint_names), len(self.motor_names)
        # Halves of states by stamp: link and motor messages may be delivered interleaved
        # (two subscriptions), so a state is complete when both halves of one stamp are in.
        self.pending: dict[int, list[Any]] = {}
        self.last_ns = -1
        self.last_state: MeasuredState | None = None
        self.now = 0.0
        self.refused_states = 0
        self.saturated = 0
        self.faults = 0
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.clock_started = not self.use_sim_time

        confirm = bool(self._declare(
            'confirm_delivery', False, 'lockstep runs: before a command, reference or '
            'diagnostics sample could leave its writer history unacknowledged, wait until '
            'every reader has it (about 5 ms once per 500 to 1000 messages); keep false in '
            'realtime',
            read_only=True))
        self.pub_command = GatedPublisher(self, JointState, topics.TORQUE_COMMAND, confirm,
                                          STREAM)
        self.pub_reference = GatedPublisher(self, JointState, topics.REFERENCE, confirm, STREAM)
        self.pub_diag = GatedPublisher(self, JointState, topics.DIAGNOSTICS, confirm, STREAM)
        self.pub_refusals = self.create_publisher(String, topics.REFUSALS, SETPOINT)
        self.create_subscription(JointState, topics.LINK_STATE, self._state_handler(
            self.link_order, 0, topics.LINK_STATE), STREAM)
        self.create_subscription(JointState, topics.MOTOR_STATE, self._state_handler(
            self.motor_order, 1, topics.MOTOR_STATE), STREAM)
        self.create_subscription(JointTrajectory, topics.TRAJECTORY, self._on_trajectory,
                                 SETPOINT)
        self.create_subscription(Float64MultiArray, topics.PRETENSION, self._on_pretension,
                                 SETPOINT)
        self.create_subscription(JointState, topics.EXTERNAL_TORQUE, self._on_torque, SETPOINT)
        if self.use_sim_time:
            self.create_subscription(Clock, '/clock', self._on_clock, CLOCK)
        self.diag_names = list(self.controller.law.diagnostic_names) + [
            'refused_inputs', 'refused_states', 'saturated']
        self.get_logger().info(f'law {law_name} on {base.name} ({self.entry.summary}); '
                               f'use_sim_time {self.use_sim_time}')

    # -- configuration -------------------------------------------------------------------

    def _declare(self, name: str, default: Any, description: str, read_only: bool = False,
                 limits: list[FloatingPointRange] | None = None) -> Any:
        return declare(self, name, default, description, read_only, limits)

    def _build_law(self, params: dict[str, Any]) -> Any:
        n, m = self.model.n_joints, self.model.n_tendons
        sizes = {'kp': n, 'kd': n, 'kz1': m, 'kz2': m}
        if self.entry.name == 'motor_pd':
            sizes = {'kp': m, 'kd': m}
        values = {k: _gain_from_param(v, sizes.get(k, 1)) for k, v in params.items()}
        try:
            return self.entry.factory(self.model, self.entry.gains_type(**values))
        except (ConfigError, TypeError) as exc:
            raise HvsaError(f'gains: {exc}') from None

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        gains = dict(self.gain_params)
        changed = False
        for p in params:
            if p.name.startswith('gains.'):
                gains[p.name[len('gains.'):]] = p.value
                changed = True
        if changed:
            try:
                law = self._build_law(gains)
            except HvsaError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            jump = self._command_jump(law)
            if jump > self.max_jump:
                return SetParametersResult(successful=False, reason=(
                    f'the new gains would change the motor torque by {jump:.3g} N m at once '
                    f'at the current state (max_gain_change_jump = {self.max_jump} N m); '
                    'change them in smaller steps'))
            self.gain_params = gains
            self.controller.law = law
            self.get_logger().info(f'gains changed: {gains}')
        for p in params:
            if p.name == 'pretension_ramp_time':
                self.controller.pretension_ramp = p.value
            elif p.name == 'external_torque_time_constant':
                self.controller.torque_time_constant = p.value
            elif p.name == 'torque_limit':
                self.torque_limit = p.value
            elif p.name == 'max_gain_change_jump':
                self.max_jump = p.value
        return SetParametersResult(successful=True)

    def _command_jump(self, law: Any) -> float:
        if self.last_state is None:
            return 0.0
        try:
            ref = self.controller.reference.evaluate(self.now)
            old = self.controller.law.compute(self.now, self.last_state, ref, False).u
            new = law.compute(self.now, self.last_state, ref, False).u
        except LawDomainError:
            return float('inf')
        return float(np.max(np.abs(new - old)))

    # -- inputs --------------------------------------------------------------------------

    def _refuse(self, what: str, exc: Exception) -> None:
        self.get_logger().warning(
            f'{what} refused ({self.controller.counters.total_refused} input(s) refused so '
            f'far); the last valid reference stays: {exc}')
        self.pub_refusals.publish(String(data=f'{what}: {exc}'))

    def _on_clock(self, msg: Clock) -> None:
        self.clock_started = True

    def _start_time(self, stamp: Any) -> float:
        return seconds(stamp_ns(stamp))

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            waypoints = []
            for i, point in enumerate(msg.points):
                waypoints.append(Waypoint(
                    seconds(stamp_ns(point.time_from_start)), np.asarray(point.positions),
                    np.asarray(point.velocities) if len(point.velocities) else None,
                    np.asarray(point.accelerations) if len(point.accelerations) else None))
                if not len(point.positions):
                    raise InputError(f'point {i}: positions are required')
            self.controller.set_trajectory(self.now, self._start_time(msg.header.stamp),
                                           list(msg.joint_names), waypoints)
        except InputError as exc:
            self._refuse('trajectory', exc)
            return
        self.get_logger().info(f'trajectory with {len(waypoints)} point(s) accepted, start '
                               f't = {max(self._start_time(msg.header.stamp), self.now):.4f} s')

    def _on_pretension(self, msg: Float64MultiArray) -> None:
        try:
            self.controller.set_pretension(self.now, list(msg.data))
        except InputError as exc:
            self._refuse('pretension', exc)
            return
        self.get_logger().info(f'pretension to {list(msg.data)} N m over '
                               f'{self.controller.pretension_ramp} s from t = {self.now:.4f} s')

    def _on_torque(self, msg: JointState) -> None:
        try:
            self.controller.set_external_torque(self.now, self._start_time(msg.header.stamp),
                                                list(msg.name), list(msg.effort))
        except InputError as exc:
            self._refuse('external_torque', exc)

    # -- control -------------------------------------------------------------------------

    def _state_handler(self, order: NameOrder, which: int, topic: str) -> Any:
        """Callback for one state topic: check it, then hand its half to :meth:`_half`."""

        def on_state(msg: JointState) -> None:
            try:
                index = order.index(msg.name)
                half = (order.field(msg.position, index, 'position'),
                        order.field(msg.velocity, index, 'velocity'))
            except InputError as exc:
                self._refuse_state(topic, exc)
                return
            self._half(stamp_ns(msg.header.stamp), which, half)

        return on_state

    def _refuse_state(self, what: str, exc: Exception) -> None:
        self.refused_states += 1
        self.get_logger().warning(f'{what} refused ({self.refused_states} so far), no command '
                                  f'for it: {exc}')

    def _half(self, ns: int, which: int, half: tuple[np.ndarray, np.ndarray]) -> None:
        if ns <= self.last_ns:
            return  # older than a state already answered
        halves = self.pending.setdefault(ns, [None, None])
        halves[which] = half
        if halves[1 - which] is None:
            if len(self.pending) > 100:  # a half that never gets its partner
                self.pending.pop(min(self.pending))
            return
        # Complete: answer it, and forget every older incomplete state.
        for stale in [k for k in self.pending if k <= ns]:
            del self.pending[stale]
        self.last_ns = ns
        self._control(ns, halves[0], halves[1])

    def _control(self, ns: int, link: tuple[np.ndarray, np.ndarray],
                 motor: tuple[np.ndarray, np.ndarray]) -> None:
        if not self.clock_started:
            return  # simulated time has not started: command nothing
        t = seconds(ns)
        self.now = t
        state = MeasuredState(link[0], link[1], motor[0], motor[1])
        self.last_state = state
        record = ns % self.diag_period_ns == 0
        try:
            command, reference = self.controller.compute(t, state, record)
        except LawDomainError as exc:
            self.faults += 1
            self.get_logger().error(f'no command at t = {t:.6f} s: {exc}')
            return
        u = command.u
        if self.torque_limit > 0.0 and np.any(np.abs(u) > self.torque_limit):
            self.saturated += 1
            u = np.clip(u, -self.torque_limit, self.torque_limit)
        self.pub_command.publish(joint_state(ns, self.motor_names, effort=u))
        if record:
            self.pub_reference.publish(joint_state(ns, self.joint_names, reference.q[0],
                                                   reference.q[1], reference.q[2]))
            counters = np.array([self.controller.counters.total_refused, self.refused_states,
                                 self.saturated], dtype=float)
            self.pub_diag.publish(joint_state(ns, self.diag_names, np.concatenate(
                (command.diagnostics, counters))))


def _load(name: str) -> Any:
    from hvsa_sim.scenario import load_scenario
    return load_scenario(name)


def _entry(name: str) -> Any:
    try:
        return law_entry(name)
    except ConfigError as exc:
        raise HvsaError(str(exc)) from None


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = ControllerNode()
        except HvsaError as exc:
            print(f'hvsa_controller: error: {exc}', file=sys.stderr)
            return 2
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
