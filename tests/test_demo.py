"""`make demo`'s executable end to end: a short run, its bag opened by two independent readers,
its report and plots written."""

import json
import os
import subprocess

import pytest

from robbit_common.testing import resolve_executable

pytestmark = pytest.mark.ros


def test_demo_records_analyses_and_the_bag_opens_in_rosbags_and_mcap_ros2(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    cmd = [
        str(resolve_executable('robbit_bringup', 'demo')),
        '--duration', '4',
        '--name', 'demo',
        '--runs-dir', str(tmp_path / 'runs'),
        '--reports-dir', str(tmp_path / 'reports'),
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert 'run summary:' in out.stdout and 'demo: report' in out.stdout
    bag = tmp_path / 'runs' / 'demo.mcap'

    with AnyReader([bag]) as reader:
        counts = {}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    print('demo bag, messages per topic:', dict(sorted(counts.items())))
    with open(bag, 'rb') as f:
        decoded = {}
        for _, channel, _, _ in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
    assert decoded == counts
    for topic in ('/clock', '/robbit/sim/state', '/robbit/encoder', '/robbit/brake/events'):
        assert counts.get(topic, 0) > 0, topic

    report_dir = tmp_path / 'reports' / 'demo'
    report = json.loads((report_dir / 'report.json').read_text())
    (entry,) = report['bags']
    for key in ('speed', 'impulse_per_distance', 'hop_frequency', 'period', 'gait', 'hops'):
        assert key in entry
    assert entry['cube_impulse_per_distance'] > 0
    assert (report_dir / 'report.csv').is_file()
    assert len(list(report_dir.glob('*.png'))) == 3
    from PIL import Image

    with Image.open(report_dir / 'demo.gif') as gif:
        assert gif.n_frames == 4 * 15  # the whole 4 s run (shorter than --gif-seconds), 15 fps


def test_a_second_demo_keeps_the_first_run(tmp_path):
    # `make demo` twice: the second run must not refuse the existing runs/demo.mcap, nor lose it
    from robbit_bringup.demo import keep_previous

    runs = tmp_path / 'runs'
    (runs / 'demo.logs').mkdir(parents=True)
    (runs / 'demo.mcap').write_bytes(b'first run')
    (runs / 'demo.logs' / 'sim_node.log').write_text('first run log')
    assert keep_previous(tmp_path / 'runs' / 'nothing.mcap') is None
    kept = keep_previous(runs / 'demo.mcap')
    assert not (runs / 'demo.mcap').exists() and not (runs / 'demo.logs').exists()
    assert kept.read_bytes() == b'first run' and kept.name.startswith('demo-')
    assert (kept.with_suffix('.logs') / 'sim_node.log').read_text() == 'first run log'
    # the same second again: a new name, nothing replaced
    (runs / 'demo.mcap').write_bytes(b'second run')
    os.utime(runs / 'demo.mcap', (kept.stat().st_mtime,) * 2)
    again = keep_previous(runs / 'demo.mcap')
    assert again != kept and again.read_bytes() == b'second run' and kept.exists()
