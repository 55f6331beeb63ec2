"""
Start the simulated motor (``sim_node``) and its step-counting ``controller_node``.

Usage::

    ros2 launch piezo_motor_ros sim.launch.py
    ros2 launch piezo_motor_ros sim.launch.py namespace:=axis1 with_controller:=false
    ros2 launch piezo_motor_ros sim.launch.py params_file:=/path/to/my_motor.yaml
    ros2 launch piezo_motor_ros sim.launch.py time_mode:=sim

Both nodes read ``params_file`` (default: the installed ``config/motor.yaml``; its ``/**``
section reaches every node, and each node takes the keys it declares). ``time_mode`` is given
to ``sim_node`` on top of the file, and the controller gets ``use_sim_time`` from it, so the two
always agree on the clock.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'piezo_motor_ros'


def generate_launch_description():
    """Describe the launch: arguments, then sim_node and (optionally) controller_node."""
    namespace = LaunchConfiguration('namespace')
    params_file = LaunchConfiguration('params_file')
    time_mode = LaunchConfiguration('time_mode')
    with_controller = LaunchConfiguration('with_controller')
    use_sim_time = ParameterValue(PythonExpression(["'", time_mode, "' == 'sim'"]),
                                  value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of both nodes and their topics (e.g. axis1)'),
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), 'config',
                                                'motor.yaml']),
            description='ROS 2 parameters file for both nodes'),
        DeclareLaunchArgument(
            'time_mode', default_value='wall', choices=['wall', 'sim'],
            description='wall: track the wall clock; sim: sim_node publishes /clock and the '
                        'controller uses it'),
        DeclareLaunchArgument(
            'with_controller', default_value='true', choices=['true', 'false'],
            description='also start controller_node'),
        Node(
            package=PACKAGE, executable='sim_node', name='sim_node', namespace=namespace,
            parameters=[params_file, {'time_mode': ParameterValue(time_mode, value_type=str)}],
            output='screen', emulate_tty=True),
        Node(
            package=PACKAGE, executable='controller_node', name='controller_node',
            namespace=namespace, parameters=[params_file, {'use_sim_time': use_sim_time}],
            output='screen', emulate_tty=True, condition=IfCondition(with_controller)),
    ])
