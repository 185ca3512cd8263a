"""robbit-animate on recorded bags: frame counts (duration x fps / speed), GIF and MP4, errors."""

import numpy as np
import pytest

from robbit_analysis import synthetic as bf


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('animate') / 'run.mcap'
    bf.write_run_bag(path, duration=4.0, rate=200.0, mocap=True)
    return path


def test_gif_frame_count_is_duration_times_fps(bag, tmp_path):
    from PIL import Image

    from robbit_analysis.animate import main

    out = tmp_path / 'run.gif'
    assert main([str(bag), '--out', str(out), '--start', '1', '--end', '3', '--fps', '10',
                 '--no-progress']) == 0  # fmt: skip
    with Image.open(out) as gif:
        assert gif.n_frames == 20  # 2 s x 10 fps
        assert gif.size == (512, 304)
        durations = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info['duration'])
    assert sum(durations) == pytest.approx(2000, abs=20)  # shown at 10 fps: 2 s


def test_speed_and_whole_bag(bag, tmp_path):
    from PIL import Image

    from robbit_analysis.animate import main

    out = tmp_path / 'fast.gif'
    assert main([str(bag), '--out', str(out), '--fps', '5', '--speed', '2', '--dpi', '30',
                 '--no-progress']) == 0  # fmt: skip
    with Image.open(out) as gif:
        assert gif.n_frames == 10  # the whole 4 s bag at 2x: 2 s x 5 fps


def test_mp4_through_imageio_ffmpeg(bag, tmp_path):
    import imageio_ffmpeg

    from robbit_analysis.animate import main

    out = tmp_path / 'run.mp4'
    assert main([str(bag), '--out', str(out), '--end', '1.5', '--fps', '12', '--dpi', '40',
                 '--no-progress']) == 0  # fmt: skip
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 18  # 1.5 s x 12 fps
    assert seconds == pytest.approx(1.5, abs=0.1)


def test_frames_follow_the_trajectory(bag):
    from robbit_analysis.animate import Animation, frame_times, load
    from robbit_analysis.scene import disc_centre

    data, geometry, window = load(bag, 1.0, 2.0)
    assert window == (1.0, 2.0)
    times = frame_times(*window, fps=10, speed=1.0)
    assert np.allclose(times, 1.0 + 0.1 * np.arange(10))
    animation = Animation(data, geometry, window)
    try:
        animation.draw(1.5)
        i = int(np.searchsorted(data['t'], 1.5, side='right')) - 1
        assert animation.disc.center == pytest.approx(
            disc_centre(geometry, data['x'][i], data['y'][i], data['phi'][i])
        )
        assert animation.cursor.get_xdata()[0] == 1.5
        assert animation.mocap.get_visible()
    finally:
        animation.close()


def test_bad_input_is_one_line(bag, tmp_path, capsys):
    from robbit_analysis.animate import main

    assert main([str(bag), '--out', str(tmp_path / 'x.avi'), '--no-progress']) == 1
    assert 'must end in .gif or .mp4' in capsys.readouterr().err
    assert main([str(bag), '--out', str(tmp_path / 'x.gif'), '--start', '9', '--end', '10']) == 1
    assert 'outside the bag' in capsys.readouterr().err
    assert main([str(bag), '--out', str(tmp_path / 'x.gif'), '--start', '2', '--end', '1']) == 1
    assert 'empty window' in capsys.readouterr().err
    assert main([str(tmp_path / 'none.mcap'), '--out', str(tmp_path / 'x.gif')]) == 1
    assert 'no such bag' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(bag), '--out', str(tmp_path / 'x.gif'), '--fps', 'nan'])
