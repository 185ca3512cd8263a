"""The graph contract, ROS-free: every topic of the Robbit stack with its type and QoS, once.

Nodes, the stack (``robbit_bringup.graph``), the recorder (what it records and the QoS it
subscribes with before discovery), the launch file and the tests read this table, so adding a
topic means adding one row here (and the node that publishes it).  Names are relative to the
``/robbit`` namespace unless they start with '/'.  QoS in rosbag2's spelling
(``reliable``/``best_effort``, ``volatile``/``transient_local``); ``rate`` is the nominal
publication rate (docs/design.md §3-§4). Every topic is recorded but ``/diagnostics`` (the
nodes' counters, robbit_common.diagnostics): the stack's run summary keeps their final values,
and the recorder's own last report could never be in its own bag.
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
    recorded: bool = True  # in a run's bag (the recorder's default topics)


# name, type, reliability, durability, view (taken by the live view) or norec (not recorded),
# nominal rate
_TABLE = """
motor/torque_setpoint  robbit_msgs/msg/MotorCommand     reliable     volatile         -     on change + heartbeat
motor/state            robbit_msgs/msg/MotorState       reliable     volatile         view  every feedback sample
encoder                robbit_msgs/msg/EncoderState     best_effort  volatile         -     every feedback sample
brake/command          robbit_msgs/msg/BrakeCommand     reliable     volatile         view  on change
brake/events           robbit_msgs/msg/BrakeEvent       reliable     transient_local  view  one per trigger
sim/state              robbit_msgs/msg/RobotState       reliable     volatile         view  1 kHz, one per sim sample
sim/paused             std_msgs/msg/Bool                reliable     transient_local  -     on ~/pause and ~/resume
hw/motor/command       robbit_msgs/msg/HwMotorCommand   reliable     volatile         -     every feedback sample
hw/motor/feedback      robbit_msgs/msg/HwMotorFeedback  best_effort  volatile         -     1 kHz (sim), EPOS2 cycle
hw/servo/command       robbit_msgs/msg/HwServoCommand   reliable     volatile         -     on change
gait/metrics           robbit_msgs/msg/GaitMetrics      reliable     volatile         view  1 Hz (publish_period)
mocap/pose             geometry_msgs/msg/PoseStamped    best_effort  volatile         view  250 Hz (rate)
/clock                 rosgraph_msgs/msg/Clock          reliable     volatile         -     1 kHz, the sim is the clock
/diagnostics           diagnostic_msgs/msg/DiagnosticArray reliable  volatile         norec 1 Hz per node (diagnostic_updater's QoS)
"""  # noqa: E501

TOPICS = tuple(
    Topic(name, type_, reliability, durability, ' '.join(rate), view == 'view', view != 'norec')
    for name, type_, reliability, durability, view, *rate in (
        line.split() for line in _TABLE.strip().splitlines()
    )
)

BY_NAME = {topic.name: topic for topic in TOPICS}
# What a run records (the recorder's default `topics`, the stack's wait for its subscriptions).
RECORDED_TOPICS = tuple(topic.name for topic in TOPICS if topic.recorded)
# The live Foxglove view (robbit_analysis.view, `stack --view`): what it takes from the graph.
VIEW_TOPICS = tuple(topic.name for topic in TOPICS if topic.view)
