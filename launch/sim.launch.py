"""Launch gear_dyn_sim with the installed parameter file (localhost-only DDS)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import SetEnvironmentVariable
from launch_ros.actions import Node


def generate_launch_description():
    params = os.path.join(get_package_share_directory('gear_dyn_ros'), 'config',
                          'sim_node.yaml')
    return LaunchDescription([
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),
        Node(package='gear_dyn_ros', executable='sim_node', name='gear_dyn_sim',
             parameters=[params], output='screen'),
    ])
