"""The simulated Robbit for native ROS 2 Jazzy: `ros2 launch robbit_bringup robbit_sim.launch.py`.

A thin mirror of `ros2 run robbit_bringup stack` (which is what runs on hosts without
`ros2 launch`, and what the tests exercise): the same nodes from robbit_bringup.graph, the same
parameter file, the same namespace and use_sim_time. Arguments:
  config:=PATH  pacing:=realtime|max|lockstep  realtime_factor:=F  record:=true|false
  bag:=PATH (default runs/robbit.mcap)  hardware:=sim|emulated
  view:=true|false (the live Foxglove view, docs/view.md)  view_port:=8765
gait_metrics (online metrics on gait/metrics, recorded) always runs.
Unlike `stack`, launch does not wait for the graph before the sim starts, nor stop after a
duration: stop it with Ctrl-C. Every node is tied to the launch process
(robbit_common.supervision): if launch dies, however it dies, each node stops (zero current,
brake released, the bag closed) instead of running on.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from robbit_bringup import graph
from robbit_common.supervision import supervised_env


def _nodes(context):
    config = LaunchConfiguration('config').perform(context)
    record = LaunchConfiguration('record').perform(context).lower() == 'true'
    hardware = LaunchConfiguration('hardware').perform(context)
    bag = LaunchConfiguration('bag').perform(context)
    ports = {'epos2': '/tmp/robbit-epos2.pty', 'servo': '/tmp/robbit-servo.pty'}
    view = LaunchConfiguration('view').perform(context).lower() == 'true'
    view_port = int(LaunchConfiguration('view_port').perform(context)) if view else None
    overrides = graph.pacing_parameters(
        LaunchConfiguration('pacing').perform(context),
        float(LaunchConfiguration('realtime_factor').perform(context)),
    )
    overrides['recorder'] = {'output': bag, 'run_parameters': config}
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            namespace=graph.NAMESPACE.strip('/'),
            parameters=[
                config,
                {'use_sim_time': spec.use_sim_time},
                dict(spec.parameters),
                overrides.get(spec.name, {}),
            ],
            output='screen',
            emulate_tty=True,
            # this function runs in the launch process: its pid is the nodes' supervisor
            additional_env=supervised_env(),
        )
        for spec in graph.sim_graph(
            record=record, hardware=hardware, ports=ports, view_port=view_port
        )
    ]


def generate_launch_description():
    default_config = os.path.join(
        get_package_share_directory('robbit_bringup'), 'config', 'robbit.yaml'
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument('config', default_value=default_config),
            DeclareLaunchArgument('pacing', default_value='realtime'),
            DeclareLaunchArgument('realtime_factor', default_value='1.0'),
            DeclareLaunchArgument('record', default_value='true'),
            DeclareLaunchArgument('bag', default_value='runs/robbit.mcap'),
            DeclareLaunchArgument('hardware', default_value='sim'),
            DeclareLaunchArgument('view', default_value='false'),
            DeclareLaunchArgument('view_port', default_value='8765'),
            OpaqueFunction(function=_nodes),
        ]
    )
