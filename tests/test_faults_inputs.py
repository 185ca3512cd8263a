"""Fault suite, bad files to every reader: bag reader, salvage, replay, Motive CSV, params files.

Each reader gets an empty file, a text file, garbage bytes, a file cut short and (bags) one
damaged inside, and must answer with one clear line naming the file (no traceback, no wrong
data), while what can be saved is saved: a cut bag salvages every complete message and says
what was lost, the source file is never changed. The nodes are tried as real processes: a bad
params file or an unknown parameter stops each Robbit node with one FATAL line naming it.
"""

from __future__ import annotations

import pathlib
import subprocess

import numpy as np
import pytest

from robbit_bag.reader import BagError, describe_salvage, read_bag, salvage_file
from robbit_common.params import StartupError, check_params_file
from robbit_common.testing import resolve_executable
from robbit_sim.motive_csv import read_motive_csv, write_motive_csv

GARBAGE = bytes(range(256)) * 4
TEXT = b'hello, this is not what you think it is\nsecond line\n'


def make_bag(path: pathlib.Path, n: int = 3000, flush_every: int = 500) -> pathlib.Path:
    """A finished bag, written by the recorder's writer: n encoder samples at 1 kHz (counts
    -i), flushed every flush_every, with the recorder's robbit record (flush_period 0.5 s)."""
    import json

    from rclpy.serialization import serialize_message

    from robbit_bag.writer import McapBagWriter, qos_dict
    from robbit_msgs.msg import EncoderState

    writer = McapBagWriter(path)
    writer.add_topic(
        '/robbit/encoder', 'robbit_msgs/msg/EncoderState', [qos_dict(reliability='best_effort')]
    )
    writer.add_metadata('robbit', {'recorder': json.dumps({'flush_period': 0.5})})
    writer.flush()
    for i in range(n):
        msg = EncoderState(counts=-i, position=0.5 * i)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, 10**9)
        writer.write('/robbit/encoder', serialize_message(msg), log_time=i * 1_000_000)
        if (i + 1) % flush_every == 0:
            writer.flush()
    writer.close()
    return path


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory):
    return make_bag(tmp_path_factory.mktemp('bags') / 'good.mcap')


def bad_bags(good: pathlib.Path, where: pathlib.Path) -> dict[str, pathlib.Path]:
    data = good.read_bytes()
    damaged = bytearray(data)
    middle = len(data) // 3
    damaged[middle : middle + 64] = bytes(64)
    files = {
        'empty': b'',
        'text': TEXT,
        'garbage': GARBAGE,
        'magic only, cut': data[:5],
        'header cut': data[:10],
        'cut in half': data[: len(data) // 2],
        'damaged inside': bytes(damaged),
    }
    paths = {}
    for name, content in files.items():
        path = where / (name.replace(' ', '_').replace(',', '') + '.mcap')
        path.write_bytes(content)
        paths[name] = path
    return paths


def one_line(text: str) -> str:
    assert '\n' not in text.strip() and 'Traceback' not in text, text
    return text


@pytest.mark.parametrize(
    'name', ['empty', 'text', 'garbage', 'magic only, cut', 'header cut', 'cut in half']
)
def test_bag_reader_names_the_file_and_what_it_is(good_bag, tmp_path, name):
    path = bad_bags(good_bag, tmp_path)[name]
    with pytest.raises(BagError) as error:
        read_bag(path)
    message = one_line(str(error.value))
    assert str(path) in message
    expected = {
        'empty': 'empty file',
        'text': 'a text file starting',
        'garbage': 'not an MCAP file (starts with bytes',
        'magic only, cut': 'cut inside the MCAP magic',
        'header cut': 'truncated',
        'cut in half': 'use --salvage',
    }[name]
    assert expected in message


def test_damaged_bag_is_refused_then_salvaged_around_the_damage(good_bag, tmp_path):
    path = bad_bags(good_bag, tmp_path)['damaged inside']
    before = path.read_bytes()
    # (a plain read_bag does not check CRCs: it refuses the file only when the damage breaks
    # the decompression or the decoding; --salvage checks every chunk's CRC)
    run = read_bag(path, salvage=True)
    report = run.salvage
    assert report['damaged_chunks'] >= 1 or report['time_lost_basis'] == 'damaged record'
    n = run.count('encoder')
    assert 0 < n < 3000
    counts = run.topic('encoder').field('counts', int)
    assert set(-counts) <= set(range(3000))  # nothing invented: every value is one written
    assert np.all(np.diff(run.topic('encoder').log_time_ns) > 0)
    one_line(describe_salvage(report))
    assert path.read_bytes() == before


def test_cut_bag_salvage_keeps_every_flushed_message_and_says_the_loss(good_bag, tmp_path):
    path = bad_bags(good_bag, tmp_path)['cut in half']
    before = path.read_bytes()
    out = tmp_path / 'fixed.mcap'
    report = salvage_file(path, out)
    fixed = read_bag(out)
    n = fixed.count('encoder')
    assert n >= 1000 and n == report['messages']  # at least the first two flushes
    assert (fixed.topic('encoder').field('counts', int) == -np.arange(n)).all()
    line = one_line(describe_salvage(report))
    assert f'{n} messages read' in line and ' s after it' in line and 'msg/s' in line
    assert report['messages_lost_estimate'] > 0  # never "~0" when time is missing
    assert path.read_bytes() == before


@pytest.mark.parametrize('name', ['empty', 'text', 'garbage', 'magic only, cut', 'header cut'])
def test_salvage_of_a_file_that_holds_nothing_says_so(good_bag, tmp_path, name):
    path = bad_bags(good_bag, tmp_path)[name]
    out = tmp_path / 'out.mcap'
    with pytest.raises(BagError) as error:
        salvage_file(path, out)
    assert str(path) in one_line(str(error.value))
    assert not out.exists()


def test_salvage_refuses_to_overwrite_its_source(good_bag, tmp_path):
    path = bad_bags(good_bag, tmp_path)['cut in half']
    with pytest.raises(BagError, match='overwrite its source'):
        salvage_file(path, path)


@pytest.mark.parametrize(
    ('name', 'expected'),
    [
        ('empty', 'empty file'),
        ('text', 'a text file starting'),
        ('garbage', 'not an MCAP file'),
        ('header cut', 'truncated'),
        ('cut in half', 'truncated'),
    ],
)
def test_replay_names_the_file_and_what_it_is(good_bag, tmp_path, name, expected):
    path = bad_bags(good_bag, tmp_path)[name]
    replay = resolve_executable('robbit_analysis', 'replay')
    out = subprocess.run(
        [str(replay), str(path), '--rate', '100'], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 1
    line = one_line(out.stderr)
    assert line.startswith(f'replay: {path}: ') and expected in line


# ------------------------------------------------------------------------------- Motive CSV


@pytest.fixture
def motive_lines(tmp_path):
    t = np.arange(6) / 240.0
    positions = np.column_stack([t, np.zeros(6), np.full(6, 0.1)])
    quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (6, 1))
    path = tmp_path / 'good.csv'
    write_motive_csv(path, t, {'robbit': (positions, quaternions)}, frame_rate=240.0)
    assert len(read_motive_csv(path).body().times) == 6
    return path.read_text().splitlines()


def edit_data_row(lines, index, column, value):
    data_start = next(i for i, line in enumerate(lines) if line.startswith('Frame,')) + 1
    cells = lines[data_start + index].split(',')
    cells[column] = value
    lines = list(lines)
    lines[data_start + index] = ','.join(cells)
    return lines, data_start + index + 1  # the file line (1-based)


@pytest.mark.parametrize(
    ('content', 'expected'),
    [
        (b'', 'empty file'),
        (TEXT, 'not a Motive CSV export'),
        (GARBAGE, 'not a text file'),
    ],
)
def test_motive_reader_refuses_non_exports_naming_the_file(tmp_path, content, expected):
    path = tmp_path / 'take.csv'
    path.write_bytes(content)
    with pytest.raises(ValueError) as error:
        read_motive_csv(path)
    message = one_line(str(error.value))
    assert message.startswith(f'{path}: ') and expected in message


@pytest.mark.parametrize(
    ('index', 'column', 'value', 'expected'),
    [
        (2, 4, 'abc', "column 5 (robbit Rotation Z): 'abc' is not a number"),
        (3, 7, 'inf', "'inf' is not a number"),
        (4, 1, '0.001', 'does not come after'),  # time runs backwards
        (1, 1, '', "time '' is not a number"),
        (5, 0, '4.5', "frame number '4.5' is not an integer"),
    ],
)
def test_motive_reader_refuses_a_bad_row_naming_file_and_line(
    motive_lines, tmp_path, index, column, value, expected
):
    lines, line_number = edit_data_row(motive_lines, index, column, value)
    path = tmp_path / 'bad.csv'
    path.write_text('\n'.join(lines) + '\n')
    with pytest.raises(ValueError) as error:
        read_motive_csv(path)
    message = one_line(str(error.value))
    assert message.startswith(f'{path}: line {line_number}') and expected in message


def test_motive_reader_keeps_occlusions_and_a_cut_export_is_refused(motive_lines, tmp_path):
    lines, _ = edit_data_row(motive_lines, 2, 4, '')  # a blank cell: an occlusion, not damage
    path = tmp_path / 'occluded.csv'
    path.write_text('\n'.join(lines) + '\n')
    track = read_motive_csv(path).body()
    assert list(track.valid) == [True, True, False, True, True, True]
    cut = tmp_path / 'cut.csv'
    cut.write_text('\n'.join(motive_lines[:4]) + '\n')  # ends inside the heading rows
    with pytest.raises(ValueError, match=f'{cut}: missing the Type/Name heading rows'):
        read_motive_csv(cut)


# ------------------------------------------------------------------------------- params files

BAD_PARAMS = {
    'empty': (b'', 'is empty'),
    'text': (b'a bare string\n', 'holds no parameters'),
    'garbage': (GARBAGE, 'parameter file'),
    'bad yaml': (b'/robbit/brake_trigger:\n  ros__parameters:\n    torque: [0.1\n', 'YAML'),
    'no ros__parameters': (b'/robbit/brake_trigger:\n  torque: 0.1\n', 'neither a node'),
}


@pytest.mark.parametrize('name', list(BAD_PARAMS))
def test_params_file_reader_refuses_bad_files(tmp_path, name):
    content, expected = BAD_PARAMS[name]
    path = tmp_path / 'p.yaml'
    path.write_bytes(content)
    with pytest.raises(StartupError) as error:
        check_params_file(path)
    message = one_line(str(error.value))
    assert str(path) in message and expected in message


NODES = [
    ('robbit_control', 'motor_driver'),
    ('robbit_control', 'brake_trigger'),
    ('robbit_sim', 'sim_node'),
    ('robbit_sim', 'mocap_node'),
    ('robbit_sim', 'epos2_emulator'),
    ('robbit_sim', 'servo_emulator'),
    ('robbit_bringup', 'recorder'),
    ('robbit_analysis', 'gait_metrics'),
]


def run_node(package, executable, ros_args, cwd, timeout=60):
    cmd = [str(resolve_executable(package, executable)), '--ros-args', *ros_args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def fatal_lines(out) -> list[str]:
    return [line for line in (out.stdout + out.stderr).splitlines() if '[FATAL]' in line]


@pytest.mark.ros
@pytest.mark.parametrize(('package', 'executable'), NODES)
def test_every_node_refuses_a_params_file_without_parameters(tmp_path, package, executable):
    path = tmp_path / 'bare.yaml'
    path.write_text('"just a string"\n')
    out = run_node(package, executable, ['--params-file', str(path)], tmp_path)
    assert out.returncode != 0
    (line,) = fatal_lines(out)
    assert f'{executable}: parameter file {path} holds no parameters' in line
    assert 'Traceback' not in out.stdout + out.stderr


@pytest.mark.ros
@pytest.mark.parametrize(('package', 'executable'), NODES)
def test_every_node_refuses_an_unknown_parameter(tmp_path, package, executable):
    args = ['-p', 'nosuchparam:=1']
    if executable == 'recorder':
        args += ['-p', f'output:={tmp_path / "r.mcap"}']
    out = run_node(package, executable, args, tmp_path)
    assert out.returncode != 0
    (line,) = fatal_lines(out)
    assert f"{executable}: unknown parameter 'nosuchparam'" in line
    assert 'Traceback' not in out.stdout + out.stderr
    assert not (tmp_path / 'r.mcap').exists()  # the recorder checks before it opens a bag


@pytest.mark.ros
@pytest.mark.parametrize('fault', ['unknown parameter', 'bare string config', 'integer torque'])
def test_stack_shows_why_a_node_did_not_start_and_leaves_no_bag(tmp_path, fault):
    args = ['--duration', '1', '--runs-dir', str(tmp_path), '--name', 'run']
    if fault == 'unknown parameter':
        args += ['-p', 'brake_trigger:nosuchparam:=1']
        shown = "unknown parameter 'nosuchparam'"
    elif fault == 'bare string config':
        config = tmp_path / 'bare.yaml'
        config.write_text('"just a string"\n')
        args += ['--config', str(config)]
        shown = 'holds no parameters'
    else:  # an integer literal for a double is accepted, then its range is checked
        args += ['-p', 'brake_trigger:torque:=-5']
        shown = 'parameter torque = -5.0 refused'
    stack = resolve_executable('robbit_bringup', 'stack')
    out = subprocess.run([str(stack), *args], capture_output=True, text=True, timeout=180)
    assert out.returncode == 1
    assert shown in out.stdout + out.stderr, out.stdout[-3000:] + out.stderr[-2000:]
    assert not (tmp_path / 'run.mcap').exists()
    if fault == 'bare string config':  # refused before any node starts
        assert 'started' not in out.stdout + out.stderr
    else:
        assert 'the run never started' in out.stdout
