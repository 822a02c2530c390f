"""Start the hvsa graph: simulator, controller and (optionally) the recorder.

Needs ``launch`` and ``launch_ros`` (a full ROS 2 install, or the pip venv with the ros2cli
bundle; with the plain pip install, ``hvsa_demo`` starts the same executables). Examples::

    ros2 launch hvsa hvsa.launch.py scenario:=antagonistic_pd record:=true output:=bags/pd
    ros2 run hvsa hvsa_cmd play antagonistic_pd     # in a second terminal
    ros2 launch hvsa hvsa.launch.py mode:=realtime control_period:=0.001 duration:=60.0

``ros2 launch hvsa hvsa.launch.py --show-args`` lists every argument. Arguments left empty keep
the value of the scenario (or of the node's default): ``control_period``, ``publish_period``,
``duration``, ``min_subscribers``. The simulator starts once ``min_subscribers`` readers of its
state topics are matched: by default the controller, the recorder (with ``record:=true``) and, in
lockstep, ``hvsa_cmd play``; in realtime setpoints come from any publisher, so play is not
waited for.
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

#: (name, default, description) of every launch argument.
ARGUMENTS = (
    ('scenario', 'antagonistic_ii', 'shipped scenario name or scenario file'),
    ('namespace', 'hvsa', 'namespace of the nodes and their topics'),
    ('mode', 'lockstep', 'simulator mode: lockstep or realtime'),
    ('control_period', '', "s; empty: the scenario's (antagonistic_ii: 0.0001). Realtime "
     'needs a period the machine can keep, e.g. 0.001'),
    ('publish_period', '', 's; period of spring/torques, /clock and diagnostics (a multiple '
     "of control_period); empty: the scenario's record period"),
    ('duration', '', "s of simulated time; empty: the scenario's"),
    ('record', 'true', 'start hvsa_recorder too (true or false)'),
    ('output', '', 'recorder: bag directory (empty: bags/hvsa_<time>)'),
    ('min_subscribers', '', 'state readers the simulator waits for before it starts; empty: '
     'the controller, plus the recorder with record:=true, plus hvsa_cmd play in lockstep'),
    ('params_file', '', 'node parameter file; empty: share/hvsa/config/antagonistic_joint.yaml'),
)

_TRUE = ('true', '1', 'yes', 'on')
_FALSE = ('false', '0', 'no', 'off')


class LaunchArgumentError(ValueError):
    """A launch argument that cannot be used; the message names it."""


def _number(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise LaunchArgumentError(f'{name}:={text!r} is not a number') from None
    if not (value > 0.0 and value < float('inf')):
        raise LaunchArgumentError(f'{name}:={text!r} must be a finite number > 0')
    return value


def _flag(name: str, text: str) -> bool:
    if text.lower() in _TRUE:
        return True
    if text.lower() in _FALSE:
        return False
    raise LaunchArgumentError(f'{name}:={text!r} must be true or false')


def _nodes(context: LaunchContext) -> list[Node]:
    arg = {name: context.launch_configurations[name] for name, _, _ in ARGUMENTS}
    params_file = arg['params_file'] or FindPackageShare('hvsa').perform(context) + \
        '/config/antagonistic_joint.yaml'
    record = _flag('record', arg['record'])
    # Typed here, not left to launch_ros: it reads values as YAML 1.1, where 1e-3 is a string.
    sim = {'scenario': arg['scenario'], 'mode': arg['mode']}
    for key in ('control_period', 'duration'):
        if arg[key]:
            sim[key] = _number(key, arg[key])
    if arg['publish_period']:
        sim['publish_period'] = _number('publish_period', arg['publish_period'])
    if arg['min_subscribers']:
        sim['min_subscribers'] = int(_number('min_subscribers', arg['min_subscribers']))
    else:
        sim['min_subscribers'] = 1 + record + (arg['mode'] == 'lockstep')
    # A recorded lockstep run loses nothing: the controller waits for the recorder's
    # acknowledgements too (in realtime a wait would delay commands).
    controller = {'scenario': arg['scenario'], 'use_sim_time': True,
                  'confirm_delivery': record and arg['mode'] == 'lockstep'}
    if arg['control_period']:
        controller['control_period'] = sim['control_period']
    if arg['publish_period']:
        controller['diagnostics_period'] = sim['publish_period']
    namespace = arg['namespace']
    nodes = [
        Node(package='hvsa', executable='hvsa_controller', namespace=namespace,
             output='screen', parameters=[params_file, controller]),
        Node(package='hvsa', executable='hvsa_sim', namespace=namespace, output='screen',
             parameters=[params_file, sim]),
    ]
    if record:
        nodes.insert(0, Node(
            package='hvsa', executable='hvsa_recorder', namespace=namespace, output='screen',
            parameters=[params_file, {'scenario': arg['scenario'], 'use_sim_time': True,
                                      'output': arg['output']}]))
    return nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=description)
          for name, default, description in ARGUMENTS),
        OpaqueFunction(function=_nodes),
    ])
