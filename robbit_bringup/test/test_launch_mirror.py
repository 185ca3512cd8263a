"""The launch file mirrors `stack`: same nodes, names, namespace, parameter file, sim time.

`launch` and `launch_ros` are not installable here (no wheels), so this test stands in
minimal stand-ins for the five names the launch file uses, records what it builds, and
compares it with the graph the stack starts. It runs the real launch file code.
"""

import importlib.util
import pathlib
import sys
import types

from ament_index_python.packages import get_package_share_directory

from robbit_bringup import graph

LAUNCH_FILE = pathlib.Path(
    get_package_share_directory('robbit_bringup'), 'launch', 'robbit_sim.launch.py'
)


class _Arg:
    def __init__(self, name, default_value):
        self.name, self.default_value = name, default_value


class _Config:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


class _Opaque:
    def __init__(self, function):
        self.function = function


class _Node:
    def __init__(self, **kwargs):
        self.kwargs = kwargs


def _load_launch(monkeypatch):
    stand_ins = {
        'launch': types.SimpleNamespace(LaunchDescription=list),
        'launch.actions': types.SimpleNamespace(
            DeclareLaunchArgument=_Arg, OpaqueFunction=_Opaque
        ),
        'launch.substitutions': types.SimpleNamespace(LaunchConfiguration=_Config),
        'launch_ros': types.SimpleNamespace(),
        'launch_ros.actions': types.SimpleNamespace(Node=_Node),
    }
    for name, module in stand_ins.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('robbit_sim_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def _launched_nodes(monkeypatch, **arguments):
    description = _load_launch(monkeypatch)
    context = {a.name: a.default_value for a in description if isinstance(a, _Arg)}
    context.update(arguments)
    (opaque,) = [a for a in description if isinstance(a, _Opaque)]
    return context, [n.kwargs for n in opaque.function(context)]


def test_launch_file_starts_the_stack_graph(monkeypatch):
    context, nodes = _launched_nodes(monkeypatch)
    expected = graph.sim_graph(record=True)
    assert [(n['package'], n['executable'], n['name']) for n in nodes] == [
        (s.package, s.executable, s.name) for s in expected
    ]
    for node, spec in zip(nodes, expected):
        assert '/' + node['namespace'] == graph.NAMESPACE
        params = node['parameters']
        assert params[0] == context['config']
        assert pathlib.Path(params[0]).name == 'robbit.yaml'
        assert params[1] == {'use_sim_time': spec.use_sim_time}
    sim = nodes[-1]['parameters'][-1]
    assert sim == {'pacing': 'realtime', 'realtime_factor': 1.0}


def test_every_launched_node_is_tied_to_the_launch_process(monkeypatch):
    """If launch dies, however it dies, its nodes stop (robbit_common.supervision; the nodes'
    side is tests/test_supervision.py): each gets the launch process's pid to watch."""
    import os

    from robbit_common.supervision import ENV

    _, nodes = _launched_nodes(monkeypatch)
    assert nodes
    for node in nodes:
        assert node['additional_env'] == {ENV: str(os.getpid())}, node['name']


def test_launch_file_without_recording_and_with_lockstep(monkeypatch):
    _, nodes = _launched_nodes(monkeypatch, record='false', pacing='lockstep')
    assert 'recorder' not in [n['name'] for n in nodes]
    assert nodes[-1]['parameters'][-1]['pacing'] == 'lockstep'


def test_graph_endpoints_are_consistent():
    nodes = graph.sim_graph(record=True)
    publishers, subscribers = graph.expected_endpoints(nodes)
    # every subscribed topic has a publisher in the graph, and the sim is the only clock
    for topic in subscribers:
        assert publishers[topic] >= 1, f'{topic} is subscribed but nobody publishes it'
    assert publishers['/clock'] == 1
    assert [n.name for n in nodes if not n.use_sim_time] == ['sim_node']
    args = graph.ros_arguments(nodes[0], '/x.yaml', [('flag', True)])
    assert args[:5] == ['--ros-args', '-r', '__ns:=/robbit', '-r', '__node:=recorder']
    assert args[-2:] == ['-p', 'flag:=true']
