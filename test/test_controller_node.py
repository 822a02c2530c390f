"""The controller node refuses bad input, counts it, and keeps the last valid reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hvsa_control import topics
from hvsa_control.ros_io import joint_state, SETPOINT, stamp, STREAM
from ros_helpers import ros_process, wait_for_subscriptions

W_N = 5.0 * math.sqrt(2.0)


@pytest.fixture
def graph(ros_context, tmp_path):
    """A running controller and a probe node publishing its inputs, reading its outputs."""
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory

    node = ros_context.create_node('probe', namespace='/hvsa')
    got = {'command': [], 'reference': [], 'diag': []}
    node.create_subscription(JointState, topics.TORQUE_COMMAND, got['command'].append, STREAM)
    node.create_subscription(JointState, topics.REFERENCE, got['reference'].append, STREAM)
    node.create_subscription(JointState, topics.DIAGNOSTICS, got['diag'].append, STREAM)
    pubs = {
        'link': node.create_publisher(JointState, topics.LINK_STATE, STREAM),
        'motor': node.create_publisher(JointState, topics.MOTOR_STATE, STREAM),
        'trajectory': node.create_publisher(JointTrajectory, topics.TRAJECTORY, SETPOINT),
        'pretension': node.create_publisher(Float64MultiArray, topics.PRETENSION, SETPOINT),
        'torque': node.create_publisher(JointState, topics.EXTERNAL_TORQUE, SETPOINT),
    }
    client = node.create_client(SetParameters, '/hvsa/hvsa_controller/set_parameters')
    with ros_process('hvsa_control.controller_node', '--ros-args', '-r', '__ns:=/hvsa',
                     env=ros_context.env(), log_path=tmp_path / 'controller.log') as proc:
        for pub in pubs.values():
            wait_for_subscriptions(pub, 1, timeout=20)
        ros_context.spin_until(lambda: client.service_is_ready(), 20, 'parameter service')
        yield Graph(ros_context, node, pubs, got, client, proc)


class Graph:
    def __init__(self, ctx, node, pubs, got, client, proc):
        self.ctx, self.node, self.pubs, self.got, self.client, self.proc = (
            ctx, node, pubs, got, client, proc)

    def settle(self, seconds: float = 0.3) -> None:
        import time
        end = time.monotonic() + seconds
        self.ctx.spin_until(lambda: time.monotonic() > end, seconds + 5)

    def state(self, ns: int, q=0.0, theta=(0.0, 0.0)) -> None:
        """Publish one link and motor state stamped ns; wait for the answer."""
        count, diags = len(self.got['command']), len(self.got['diag'])
        self.pubs['link'].publish(joint_state(ns, ['joint'], np.array([q]), np.zeros(1),
                                              np.zeros(1)))
        self.pubs['motor'].publish(joint_state(ns, ['motor_1', 'motor_2'], np.array(theta),
                                               np.zeros(2), np.zeros(2)))
        # Every state here is on the 1 ms diagnostics grid, so diagnostics follow the command.
        self.ctx.spin_until(lambda: len(self.got['command']) > count
                            and len(self.got['diag']) > diags, 10, 'a command')

    def trajectory(self, names, points, start_ns=0) -> None:
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
        msg = JointTrajectory(joint_names=names)
        msg.header.stamp = stamp(start_ns)
        for t, pos, vel in points:
            p = JointTrajectoryPoint(positions=pos, velocities=vel)
            p.time_from_start.sec, p.time_from_start.nanosec = int(t), int(round(
                (t - int(t)) * 1e9))
            msg.points.append(p)
        self.pubs['trajectory'].publish(msg)

    def pretension(self, values) -> None:
        from std_msgs.msg import Float64MultiArray
        self.pubs['pretension'].publish(Float64MultiArray(data=list(values)))

    def diag(self, name: str) -> float:
        msg = self.got['diag'][-1]
        return msg.position[list(msg.name).index(name)]

    def set_param(self, name: str, value):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()])
        future = self.client.call_async(request)
        self.ctx.spin_until(lambda: future.done(), 10, f'set {name}')
        return future.result().results[0]


def test_bad_setpoints_are_refused_counted_and_the_last_reference_stays(graph):
    graph.pretension([W_N])
    graph.settle()
    graph.state(0)
    assert graph.diag('refused_inputs') == 0
    bad = [
        lambda: graph.trajectory(['joint'], [(0.5, [math.nan], [])]),           # not finite
        lambda: graph.trajectory(['elbow'], [(0.5, [0.1], [])]),                # unknown joint
        lambda: graph.trajectory(['joint'], [(0.5, [0.1], []), (0.4, [0.2], [])]),  # order
        lambda: graph.trajectory(['joint'], [(0.5, [0.1], [1.0])]),            # not at rest
        lambda: graph.trajectory(['joint'], [(0.5, [0.1, 0.2], [])]),           # size
        lambda: graph.trajectory(['joint'], [(0.05, [3.0], [])]),   # tendons would push
        lambda: graph.pretension([-1.0]),                                       # pushes
        lambda: graph.pretension([1.0, 2.0]),                                   # size
        lambda: graph.pubs['torque'].publish(joint_state(0, ['elbow'], effort=np.ones(1))),
    ]
    for send in bad:
        send()
    graph.settle(0.5)
    graph.state(1_000_000)
    assert graph.diag('refused_inputs') == len(bad)
    log = graph.proc.log()
    for text in ('must be finite', "names ['elbow']", 'strictly greater', 'at rest',
                 'needs 1 values', 'would push', 'must be >= 0', 'needs 1 value(s)'):
        assert text in log, text
    # The last valid reference (hold at 0, pretension kept) is still in force.
    ref = graph.got['reference'][-1]
    assert ref.position[0] == 0.0 and ref.velocity[0] == 0.0
    # A valid trajectory after all that is accepted and followed; it starts once the 1 s
    # pretension ramp is done (before that the tendons could not carry the motion).
    graph.trajectory(['joint'], [(0.5, [0.2], [])], start_ns=1_500_000_000)
    graph.settle()
    graph.state(1_800_000_000)
    assert 0.0 < graph.got['reference'][-1].position[0] < 0.2
    assert graph.diag('refused_inputs') == len(bad)


def test_bad_states_get_no_command_and_are_counted(graph):
    graph.pretension([W_N])
    graph.settle()
    graph.state(0)
    commands = len(graph.got['command'])
    graph.pubs['link'].publish(joint_state(1_000_000, ['joint'], np.array([math.nan]),
                                           np.zeros(1), np.zeros(1)))
    graph.pubs['motor'].publish(joint_state(1_000_000, ['motor_1', 'motor_2'], np.zeros(2),
                                            np.zeros(2), np.zeros(2)))
    graph.settle()
    assert len(graph.got['command']) == commands
    graph.state(2_000_000)
    assert graph.diag('refused_states') == 1
    assert 'link/joint_states refused' in graph.proc.log()


def test_unsafe_gain_changes_are_refused_with_a_reason(graph):
    graph.pretension([W_N])
    graph.settle()
    graph.state(0, q=0.01)  # off the reference: the target stiffness matters here
    result = graph.set_param('gains.kz1', [100.0, 200.0, 200.0, 100.0])
    assert not result.successful and 'positive definite' in result.reason
    result = graph.set_param('gains.kp', [5000.0])
    assert not result.successful and 'max_gain_change_jump' in result.reason
    result = graph.set_param('gains.kp', [501.0])
    assert result.successful, result.reason
    result = graph.set_param('law', 'motor_pd')
    assert not result.successful  # read-only
