"""Start the hvsa graph: simulator, controller and (optionally) the recorder, in namespace hvsa.

Needs a full ROS 2 install (``launch`` and ``launch_ros`` have no PyPI wheels; with the pip
install, ``hvsa_demo`` starts the same executables). Example::

    ros2 launch hvsa hvsa.launch.py scenario:=antagonistic_pd mode:=lockstep record:=true \
        output:=bags/pd
    ros2 run hvsa hvsa_cmd play antagonistic_pd     # in a second terminal

In lockstep the simulator waits for ``min_subscribers`` readers of its state topics: 1 (the
controller), 2 with the recorder, one more for ``hvsa_cmd play``.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    scenario = LaunchConfiguration('scenario')
    params = PathJoinSubstitution([FindPackageShare('hvsa'), 'config',
                                   'antagonistic_joint.yaml'])
    common = {'scenario': scenario, 'use_sim_time': True}
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='antagonistic_ii',
                              description='shipped scenario name or scenario file'),
        DeclareLaunchArgument('mode', default_value='lockstep',
                              description='lockstep or realtime'),
        DeclareLaunchArgument('record', default_value='true',
                              description='start hvsa_recorder too'),
        DeclareLaunchArgument('output', default_value='',
                              description='bag directory (empty: bags/hvsa_<time>)'),
        DeclareLaunchArgument('min_subscribers', default_value='3',
                              description='lockstep: controller, recorder and hvsa_cmd play'),
        Node(package='hvsa', executable='hvsa_recorder', namespace='hvsa', output='screen',
             condition=IfCondition(LaunchConfiguration('record')),
             parameters=[params, {'scenario': scenario, 'use_sim_time': True,
                                  'output': LaunchConfiguration('output')}]),
        Node(package='hvsa', executable='hvsa_controller', namespace='hvsa', output='screen',
             parameters=[params, common]),
        Node(package='hvsa', executable='hvsa_sim', namespace='hvsa', output='screen',
             parameters=[params, {'scenario': scenario, 'mode': LaunchConfiguration('mode'),
                                  'min_subscribers': LaunchConfiguration('min_subscribers')}]),
    ])
