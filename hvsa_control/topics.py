"""Topic names, message types and QoS shared by the offline runner, the nodes and the recorder.

All names are relative, so a node started in a namespace (the demo uses ``hvsa``) publishes
``/hvsa/link/joint_states`` and so on. A bag written offline uses the same names under the
``/hvsa`` namespace, so one analysis reads bags from either source.
"""

from __future__ import annotations

from typing import Final

#: Node names (hvsa_cmd sets parameters of, and waits for, the nodes by these names).
SIM_NODE: Final = 'hvsa_sim'
CONTROLLER_NODE: Final = 'hvsa_controller'
RECORDER_NODE: Final = 'hvsa_recorder'

#: Namespace the offline runner writes under and the demo graph runs in.
DEFAULT_NAMESPACE: Final = 'hvsa'

LINK_STATE: Final = 'link/joint_states'
MOTOR_STATE: Final = 'motor/joint_states'
SPRING_STATE: Final = 'spring/torques'
TORQUE_COMMAND: Final = 'motor/torque_command'
REFERENCE: Final = 'reference'
PRETENSION: Final = 'pretension'
EXTERNAL_TORQUE: Final = 'external_torque'
DIAGNOSTICS: Final = 'controller/diagnostics'
TRAJECTORY: Final = 'trajectory'
#: Why the controller refused a setpoint, one std_msgs/String per refusal (for hvsa_cmd).
REFUSALS: Final = 'controller/refusals'
#: What stopped or braked the simulator (plant fault, communication reflex, its reset), one
#: std_msgs/String each.
SIM_FAULTS: Final = 'sim/faults'
#: std_srvs/Trigger service of the simulator that releases a tripped communication reflex.
SIM_RESET: Final = '~/reset'
#: The URDF of the simulated robot (std_msgs/String, latched), as robot_state_publisher reads
#: it. Not in MESSAGE_TYPES: a bag names its scenario, and with it the robot; give it to the
#: recorder's ``topics`` with its type to record it too.
ROBOT_DESCRIPTION: Final = 'robot_description'

JOINT_STATE_TYPE: Final = 'sensor_msgs/msg/JointState'
FLOAT_ARRAY_TYPE: Final = 'std_msgs/msg/Float64MultiArray'
TRAJECTORY_TYPE: Final = 'trajectory_msgs/msg/JointTrajectory'
STRING_TYPE: Final = 'std_msgs/msg/String'

#: Every topic hvsa publishes and records by default, with its message type (rosbags
#: spelling).
MESSAGE_TYPES: Final[dict[str, str]] = {
    LINK_STATE: JOINT_STATE_TYPE,
    MOTOR_STATE: JOINT_STATE_TYPE,
    SPRING_STATE: JOINT_STATE_TYPE,
    TORQUE_COMMAND: JOINT_STATE_TYPE,
    REFERENCE: JOINT_STATE_TYPE,
    PRETENSION: FLOAT_ARRAY_TYPE,
    EXTERNAL_TORQUE: JOINT_STATE_TYPE,
    DIAGNOSTICS: JOINT_STATE_TYPE,
    TRAJECTORY: TRAJECTORY_TYPE,
    REFUSALS: STRING_TYPE,
    SIM_FAULTS: STRING_TYPE,
}


def absolute(topic: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Return ``/namespace/topic`` for a relative topic name."""
    namespace = namespace.strip('/')
    return f'/{namespace}/{topic}' if namespace else f'/{topic}'
