"""The synthetic run bags (robbit_analysis.synthetic) read back as they were built."""

import numpy as np

from robbit_analysis.synthetic import periodic_brakes, write_run_bag


def test_factory_bag_reads_back(tmp_path):
    from robbit_bag.reader import read_bag

    brakes = periodic_brakes(duration=2.0)
    write_run_bag(tmp_path / 'b.mcap', brake_times=brakes, duration=2.0, mocap=True)
    run = read_bag(tmp_path / 'b.mcap')
    assert run.count('sim/state') == 1001
    assert run.count('mocap/pose') == 501
    assert run.count('brake/events') == len(brakes)
    assert np.allclose(run.topic('brake/events').t, brakes, atol=1e-9)
    assert run.topic('/robbit/sim/state') is run.topic('sim/state')
