"""
ROS 2 launch file for users with a full ROS 2 install (ros2 launch kaplan_fcr_ros
kaplan_fcr.launch.py). Without one, `kaplan-fcr launch` does the same in Python.

Arguments: params_file (default: the package's config/ros/study_params.yaml), namespace,
governor (builtin | external), loopback (true: every node's DDS sockets on 127.0.0.1 only,
through the shipped Fast DDS profile fastdds_loopback.xml, as `kaplan-fcr launch` does).

Every node keeps its own name (no ``name=``: launch_ros would pass ``-r __node:=NAME``, which
renames every node of the process, the recorder's helper node ``mcap_recorder_tap`` too). The
parameter file's sections match the nodes under any namespace (``/**/NAME``). The run ends
when the recorder has closed the bag: its exit shuts the launch down, and with it every node.
test/test_launch_file.py checks all of this without launch_ros.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, RegisterEventHandler, SetEnvironmentVariable,
                            Shutdown)
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

#: The graph's executables (setup.py: entry points and lib/kaplan_fcr_ros/), recorder first.
NODES = ('mcap_recorder', 'fcr_evaluator', 'kaplan_plant', 'fcr_governor', 'fcr_injector')


def generate_launch_description():
    share = get_package_share_directory('kaplan_fcr_ros')
    params = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    builtin = PythonExpression(["'", LaunchConfiguration('governor'), "' == 'builtin'"])
    loopback = IfCondition(LaunchConfiguration('loopback'))
    profile = os.path.join(share, 'launch', 'fastdds_loopback.xml')
    nodes = {
        name: Node(package='kaplan_fcr_ros', executable=name, namespace=namespace,
                   parameters=[params], output='screen',
                   condition=IfCondition(builtin) if name == 'fcr_governor' else None)
        for name in NODES
    }
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=os.path.join(
            share, 'config', 'ros', 'study_params.yaml')),
        DeclareLaunchArgument('namespace', default_value=''),
        DeclareLaunchArgument('governor', default_value='builtin'),
        DeclareLaunchArgument('loopback', default_value='true'),
        SetEnvironmentVariable('FASTDDS_DEFAULT_PROFILES_FILE', profile, condition=loopback),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET', condition=loopback),
        *nodes.values(),
        RegisterEventHandler(OnProcessExit(
            target_action=nodes['mcap_recorder'],
            on_exit=[Shutdown(reason='the run is over: the recorder closed the bag')])),
    ])
