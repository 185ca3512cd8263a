"""Motive CSV export reader/writer (ROS-free): header rows, units, axes, occlusions."""

import math

import numpy as np
import pytest

from robbit_sim.mocap_frames import planar_to_pose, pose_to_planar
from robbit_sim.motive_csv import read_motive_csv, write_motive_csv

# A hand-written export in the 1.23 layout of docs/hardware.md (Y-up, mm),
# with a rigid-body marker column and a mean marker error the reader must skip.
HAND_WRITTEN = '\n'.join(
    [
        'Format Version,1.23,Take Name,Take 2024-01-01,Capture Frame Rate,240.000000,'
        'Export Frame Rate,240.000000,Capture Start Time,2024-01-01 12.05.03.445 P.M.,'
        'Total Frames in Take,3,Total Exported Frames,3,Rotation Type,Quaternion,'
        'Length Units,Millimeters,Coordinate Space,Global',
        '',
        ',Type,' + 'Rigid Body,' * 8 + 'Rigid Body Marker,Rigid Body Marker,Rigid Body Marker',
        ',Name,' + 'robbit,' * 8 + 'robbit:Marker1,robbit:Marker1,robbit:Marker1',
        ',ID,1,1,1,1,1,1,1,1,2,2,2',
        ',,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error,'
        'Position,Position,Position',
        'Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,X,Y,Z',
        '0,0.000000,0.000000,0.000000,0.000000,1.000000,100.0,100.0,-0.0,0.000120,5,5,5',
        '1,0.004167,,,,,,,,,5,5,5',
        '2,0.008333,0.000000,0.000000,0.000000,1.000000,110.0,100.0,-20.0,0.000110,5,5,5',
        '',
    ]
)


def test_reads_hand_written_export(tmp_path):
    path = tmp_path / 'take.csv'
    path.write_text(HAND_WRITTEN)
    take = read_motive_csv(path)
    assert take.format_version == '1.23'
    assert take.frame_rate == 240.0
    assert take.length_scale == 1e-3
    assert list(take.rigid_bodies) == ['robbit']  # the marker columns are not a body
    track = take.body()
    np.testing.assert_allclose(track.times, [0.0, 0.004167, 0.008333])
    np.testing.assert_array_equal(track.valid, [True, False, True])  # blank cells: occlusion
    np.testing.assert_allclose(track.positions[0], [0.1, 0.1, 0.0])
    world = take.world_track('robbit', up_axis='y')
    np.testing.assert_allclose(world.positions[2], [0.11, 0.02, 0.1])  # (x, -z, y)
    assert np.isnan(world.positions[1]).all()


def test_planar_poses_round_trip_through_a_written_export(tmp_path):
    times = np.arange(20) / 250.0
    planar = [(0.01 * i, 0.1 + 0.002 * i, -0.15 * i) for i in range(20)]
    poses = [planar_to_pose(*p) for p in planar]
    positions = np.array([p for p, _ in poses])
    quaternions = np.array([q for _, q in poses])
    valid = np.ones(20, dtype=bool)
    valid[5:8] = False
    path = tmp_path / 'sim.csv'
    write_motive_csv(
        path,
        times,
        {'robbit': (positions, quaternions, valid), 'other': (positions + 1.0, quaternions)},
        frame_rate=250.0,
        parent_row=True,
    )
    take = read_motive_csv(path)
    assert set(take.rigid_bodies) == {'robbit', 'other'}
    world = take.world_track('robbit')
    np.testing.assert_array_equal(world.valid, valid)
    np.testing.assert_allclose(world.times, times, atol=1e-6)
    for i in np.flatnonzero(valid):
        x, y, phi = pose_to_planar(world.positions[i], world.quaternions[i])
        assert x == pytest.approx(planar[i][0], abs=1e-9)
        assert y == pytest.approx(planar[i][1], abs=1e-9)
        assert math.remainder(phi - planar[i][2], 2 * math.pi) == pytest.approx(0.0, abs=1e-8)


@pytest.mark.parametrize(('units', 'scale'), [('Meters', 1.0), ('Millimeters', 1e-3)])
def test_units(tmp_path, units, scale):
    path = tmp_path / 'u.csv'
    write_motive_csv(
        path,
        [0.0],
        {'b': (np.array([[0.5, 0.0, 0.25]]), np.array([[0.0, 0.0, 0.0, 1.0]]))},
        frame_rate=100.0,
        length_units=units,
        up_axis='z',
    )
    take = read_motive_csv(path)
    assert take.length_scale == scale
    np.testing.assert_allclose(take.world_track(up_axis='z').positions[0], [0.5, 0.0, 0.25])


def test_rejects_euler_and_non_exports(tmp_path):
    path = tmp_path / 'e.csv'
    path.write_text(HAND_WRITTEN.replace('Rotation Type,Quaternion', 'Rotation Type,XYZ'))
    with pytest.raises(ValueError, match='Quaternion'):
        read_motive_csv(path)
    path.write_text('a,b,c\n1,2,3\n')
    with pytest.raises(ValueError, match='Format Version'):
        read_motive_csv(path)


def test_unknown_body_is_named(tmp_path):
    path = tmp_path / 'take.csv'
    path.write_text(HAND_WRITTEN)
    with pytest.raises(ValueError, match='robbit'):
        read_motive_csv(path).body('nope')
