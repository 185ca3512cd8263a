"""The graph contract, ROS-free: every topic of the Robbit stack with its type and QoS, once.

Nodes, the stack (``robbit_bringup.graph``), the recorder (what it records and the QoS it
subscribes with before discovery), the launch file and the tests read this table, so adding a
topic means adding one row here (and the node that publishes it).  Names are relative to the
``/robbit`` namespace unless they start with '/'.  QoS in rosbag2's spelling
(``reliable``/``best_effort``, ``volatile``/``transient_local``); ``rate`` is the nominal
publication rate (docs/design.md §3-§4).
"""

from __future__ import annotations

from typing import NamedTuple

NAMESPACE = '/robbit'


class Topic(NamedTuple):
    name: str
    type: str  # 'package/msg/Type'
    reliability: str  # reliable | best_effort
    durability: str  # volatile | transient_local
    rate: str  # nominal rate, for readers of the table
    view: bool = False  # taken by the live Foxglove view


TOPICS = (
    Topic('motor/torque_setpoint', 'robbit_msgs/msg/MotorCommand', 'reliable', 'volatile',
          'on change + heartbeat (brake_trigger)'),
    Topic('motor/state', 'robbit_msgs/msg/MotorState', 'reliable', 'volatile',
          'every feedback sample', view=True),
    Topic('encoder', 'robbit_msgs/msg/EncoderState', 'best_effort', 'volatile',
          'every feedback sample (1 kHz sim)'),
    Topic('brake/command', 'robbit_msgs/msg/BrakeCommand', 'reliable', 'volatile',
          'on change', view=True),
    Topic('brake/events', 'robbit_msgs/msg/BrakeEvent', 'reliable', 'transient_local',
          'one per trigger', view=True),
    Topic('sim/state', 'robbit_msgs/msg/RobotState', 'reliable', 'volatile',
          '1 kHz (one per sim sample)', view=True),
    Topic('hw/motor/command', 'robbit_msgs/msg/HwMotorCommand', 'reliable', 'volatile',
          'every feedback sample'),
    Topic('hw/motor/feedback', 'robbit_msgs/msg/HwMotorFeedback', 'best_effort', 'volatile',
          '1 kHz (sim) / EPOS2 cycle'),
    Topic('hw/servo/command', 'robbit_msgs/msg/HwServoCommand', 'reliable', 'volatile',
          'on change'),
    Topic('gait/metrics', 'robbit_msgs/msg/GaitMetrics', 'reliable', 'volatile',
          '1 Hz (publish_period)', view=True),
    Topic('mocap/pose', 'geometry_msgs/msg/PoseStamped', 'best_effort', 'volatile',
          '250 Hz (rate)', view=True),
    Topic('/clock', 'rosgraph_msgs/msg/Clock', 'reliable', 'volatile',
          '1 kHz (the sim is the clock)'),
)  # fmt: skip

BY_NAME = {topic.name: topic for topic in TOPICS}
# What a run records (the recorder's default `topics`, the stack's wait for its subscriptions).
RECORDED_TOPICS = tuple(topic.name for topic in TOPICS)
# The live Foxglove view (robbit_analysis.view, `stack --view`): what it takes from the graph.
VIEW_TOPICS = tuple(topic.name for topic in TOPICS if topic.view)
