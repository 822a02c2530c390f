"""The simulator in realtime mode: stale commands are counted and replaced by the policy."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hvsa_control import topics
from hvsa_control.ros_io import joint_state, STREAM
from ros_helpers import ros_process


@pytest.mark.parametrize('policy', ['zero', 'hold'])
def test_a_command_that_stops_coming_is_replaced_by_the_policy(ros_context, tmp_path, policy):
    from sensor_msgs.msg import JointState

    node = ros_context.create_node('one_shot_controller', namespace='/hvsa')
    motor: list[JointState] = []
    node.create_subscription(JointState, topics.LINK_STATE, lambda _m: None, STREAM)
    node.create_subscription(JointState, topics.MOTOR_STATE, motor.append, STREAM)
    pub = node.create_publisher(JointState, topics.TORQUE_COMMAND, STREAM)
    stats = tmp_path / 'stats.json'
    with ros_process('hvsa_sim.sim_node', '--ros-args', '-r', '__ns:=/hvsa',
                     '-p', 'mode:=realtime', '-p', 'control_period:=0.001',
                     '-p', 'duration:=1.0', '-p', 'command_timeout:=0.05',
                     '-p', f'stale_command_policy:={policy}', '-p', f'stats_file:={stats}',
                     env=ros_context.env(), log_path=tmp_path / 'sim.log') as sim:
        # Answer the first state once, then fall silent.
        ros_context.spin_until(lambda: motor, timeout=30, what='the first state')
        first = motor[0].header.stamp
        pub.publish(joint_state(first.sec * 10**9 + first.nanosec, ['motor_1', 'motor_2'],
                                effort=np.array([1.5, -0.5])))
        ros_context.spin_until(lambda: sim.returncode is not None, timeout=60,
                               what='the simulator to finish')
        assert sim.returncode == 0, sim.log_tail()
        assert f"applying policy '{policy}'" in sim.log()
    summary = json.loads(stats.read_text())
    # 1 s at 1 kHz; the single command is fresh for the 50 ms timeout, stale after that.
    assert summary['mode'] == 'realtime' and summary['simulated_s'] == pytest.approx(1.0)
    assert 900 <= summary['stale_periods'] <= 960
    late = [m for m in motor if m.header.stamp.sec * 1.0 + m.header.stamp.nanosec * 1e-9 > 0.5]
    assert late, 'no state after 0.5 s arrived'
    expected = [0.0, 0.0] if policy == 'zero' else [1.5, -0.5]
    for m in late:
        assert list(m.effort) == expected
