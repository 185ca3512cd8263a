"""A stack run recorded as a split bag (`robbit-stack --max-bag-duration 10`), read as one bag by
rosbags, robbit-bag info and robbit-analyze: issue 23's first target.

Every topic of the stack has one publisher, so the publisher sequence numbers the recorder
stores (MCAP `sequence`) count each topic's messages: across the files of the bag they must run
without a double, and every gap must be one the recorder itself counted as lost (and logged).
"""

import itertools
import json
import subprocess
import sys

from mcap.reader import make_reader
import pytest
from test_stack import run_stack

from robbit_bag.layout import bag_files, read_metadata
from robbit_common.testing import resolve_executable

pytestmark = pytest.mark.ros


@pytest.mark.slow
def test_a_60_s_run_split_every_10_s_is_one_bag_without_loss_or_doubles(tmp_path):
    from rosbags.highlevel import AnyReader

    out, summary, _ = run_stack(
        tmp_path,
        '--duration', '60',
        '--pacing', 'lockstep',
        '--max-bag-duration', '10',
        name='split',
        timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    bag = tmp_path / 'split'
    assert summary['bag'] == str(bag) and bag.is_dir()
    files = bag_files(bag)
    assert len(files) >= 6, [f.name for f in files]
    assert [f.name for f in files] == read_metadata(bag)['relative_file_paths']

    # sequence numbers per topic over the files in order, and the file boundaries
    sequences: dict[str, list[int]] = {}
    for f in files:
        with open(f, 'rb') as handle:
            reader = make_reader(handle)
            for _s, channel, message in reader.iter_messages():
                sequences.setdefault(channel.topic, []).append(message.sequence)
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    lost = json.loads(metadata['robbit_recorder']['lost_messages'])
    for topic, seq in sequences.items():
        assert all(b > a for a, b in itertools.pairwise(seq)), f'{topic}: a double'
        gaps = (seq[-1] - seq[0] + 1) - len(seq)
        assert gaps == lost.get(topic, 0), f'{topic}: {gaps} missing, recorder counted {lost}'
    assert sum(lost.values()) <= 0.001 * sum(len(s) for s in sequences.values()), lost

    # rosbags opens the directory as one bag; robbit-bag info gives the same counts
    with AnyReader([bag]) as reader:
        counts: dict[str, int] = {}
        for connection, _t, _raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
        assert reader.duration > 55e9
    assert counts == {t: len(s) for t, s in sequences.items()}
    info = subprocess.run(
        [str(resolve_executable('robbit_bag', 'bag')), 'info', '--json', str(bag)],
        capture_output=True,
        text=True,
        check=True,
    )
    figures = json.loads(info.stdout)
    assert {t: v['count'] for t, v in figures['topics'].items()} == counts
    assert figures['recorder']['lost_total'] == sum(lost.values())

    # the project's own analysis takes the directory
    report_dir = tmp_path / 'report'
    analyzed = subprocess.run(
        [
            sys.executable,
            '-m',
            'robbit_analysis.analyze',
            str(bag),
            '--out',
            str(report_dir),
            '--no-plots',
        ],
        capture_output=True,
        text=True,
    )
    assert analyzed.returncode == 0, analyzed.stderr
    (entry,) = json.loads((report_dir / 'report.json').read_text())['bags']
    assert entry['name'] == 'split' and entry['hops'] >= 20  # in its 10 s window
    # every file read: the whole run's sim/state, and the run's parameters
    assert entry['messages']['/robbit/sim/state'] == counts['/robbit/sim/state']
    assert entry['run_parameters']
