"""
Launch the flow-state estimator node.

    ros2 launch aerostate_ros estimator.launch.py namespace:=ac1 \
        params_file:=my_estimator.yaml use_sim_time:=true

Arguments: ``params_file`` (default the packaged
``share/aerostate_ros/config/estimator.yaml``, keyed ``/**`` so that it
applies under any namespace), ``namespace`` (default none: the node is
``/aerostate_estimator``), ``use_sim_time`` (default false; true: the node's
clock is ``/clock``, as ``ros2 bag play --clock`` publishes it). Topics are
remapped the ROS way in a launch file of one's own (``remappings=[('imu',
'/mavros/imu/data')]``) or on the command line (``ros2 run aerostate_ros
estimator --ros-args -r imu:=/mavros/imu/data``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Return the estimator node with the three launch arguments."""
    packaged = os.path.join(get_package_share_directory('aerostate_ros'), 'config',
                            'estimator.yaml')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', default_value=packaged,
            description='ROS parameter file of the estimator (the packaged one by default)'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of the node and its topics (one per aircraft)'),
        DeclareLaunchArgument(
            'use_sim_time', default_value='false',
            description='true: the node runs on /clock (bag replays)'),
        Node(
            package='aerostate_ros',
            executable='estimator',
            name='aerostate_estimator',
            namespace=LaunchConfiguration('namespace'),
            parameters=[LaunchConfiguration('params_file'),
                        {'use_sim_time': LaunchConfiguration('use_sim_time')}],
            output='screen',
        ),
    ])
