"""
Launch gear_dyn_sim with a parameter file and a few overrides.

Arguments (``ros2 launch gear_dyn_ros sim.launch.py NAME:=VALUE``):

- ``params_file``: the parameter file (default: the installed ``config/sim_node.yaml``);
- ``gear_pair``: preset name or path of a ``model: physical`` file; empty (the default):
  the parameter file's;
- ``record_path``: bag to record to from the start; empty (the default): the parameter
  file's (``''`` there: no recording);
- ``namespace``: namespace of the node (default none: ``/gear_dyn_sim``).

An empty ``gear_pair`` or ``record_path`` leaves the parameter file's value, so a file of
your own is never overridden by a default of this file (the overrides are built once the
arguments are known, in an OpaqueFunction).  Nothing of the environment is set: DDS
discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_DOMAIN_ID``) is the caller's choice.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

#: Launch arguments that override a parameter of the file when not empty.
OVERRIDES = {'gear_pair': 'gear_pair', 'record_path': 'record.path'}


def node_actions(context):
    """Return the sim_node action, with the non-empty overrides after the file."""
    overrides = {}
    for argument, parameter in OVERRIDES.items():
        value = LaunchConfiguration(argument).perform(context)
        if value:
            overrides[parameter] = value
    parameters = [LaunchConfiguration('params_file')] + ([overrides] if overrides else [])
    return [Node(package='gear_dyn_ros', executable='sim_node', name='gear_dyn_sim',
                 namespace=LaunchConfiguration('namespace'), parameters=parameters,
                 output='screen')]


def generate_launch_description():
    params = os.path.join(get_package_share_directory('gear_dyn_ros'), 'config',
                          'sim_node.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=params,
                              description='sim_node parameter file'),
        DeclareLaunchArgument('gear_pair', default_value='',
                              description="preset or gear-pair file; '' = the file's"),
        DeclareLaunchArgument('record_path', default_value='',
                              description="bag to record to; '' = the file's"),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of gear_dyn_sim'),
        OpaqueFunction(function=node_actions),
    ])
