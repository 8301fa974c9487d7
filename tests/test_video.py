"""Videos of greedy rollouts: frames at the stated rate from MuJoCo's renderer, files that
read back with as many frames of that size, written atomically."""

from __future__ import annotations

import math

import imageio_ffmpeg
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from replication import controllers, env, paths
from replication.outputs import video
from replication.rollout import rollout
from replication.runs import spec as spec_mod
from replication.runs import sweep
from replication.validation import StorageError

CAP = 120  # iterations


@pytest.fixture(scope="module")
def rendered():
    e = env.load("gazebo", seed=0, max_iterations=CAP)
    frames, table = video.rollout_frames(
        e, controllers.PID(), seed=3, title="PID · gazebo", fps=10, speed=0.5, size=(96, 128)
    )
    return frames, table


def test_a_frame_per_stated_slice_of_simulated_time(rendered):
    frames, table = rendered
    every = 0.5 / 10  # speed / fps: 50 ms of simulated time per frame
    times = table["time_s"].to_numpy()
    # One frame at the first iteration, then one each time the clock passes the next
    # multiple of ``every``, and one at the last iteration.
    expected, due = 0, 0.0
    for k, t in enumerate(times):
        if t + 1e-12 >= due or k == len(times) - 1:
            expected += 1
            due += every
    assert len(frames) == expected
    assert len(frames) == pytest.approx(times[-1] / every + 1, abs=2)
    assert all(f.shape == (96, 128, 3) and f.dtype == np.uint8 for f in frames)
    assert len({f.tobytes() for f in frames}) > len(frames) // 2  # the robot moves


def test_rendering_only_reads_the_simulation(rendered):
    _, table = rendered
    plain = rollout(env.load("gazebo", seed=0, max_iterations=CAP), controllers.PID(), seed=3)
    pd.testing.assert_frame_equal(plain, table)


def test_the_same_seed_renders_the_same_frames(rendered):
    frames, _ = rendered
    e = env.load("gazebo", seed=0, max_iterations=CAP)
    again, _ = video.rollout_frames(
        e, controllers.PID(), seed=3, title="PID · gazebo", fps=10, speed=0.5, size=(96, 128)
    )
    assert len(again) == len(frames)
    assert all(np.array_equal(a, b) for a, b in zip(again, frames, strict=True))


def test_mp4_reads_back_with_every_frame(rendered, tmp_path):
    frames, _ = rendered
    path = video.write(frames, tmp_path / "v.mp4", fps=10)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (128, 96) and meta["fps"] == pytest.approx(10)
    back = [np.frombuffer(b, np.uint8).reshape(96, 128, 3) for b in reader]
    assert len(back) == len(frames)
    error = np.mean([np.abs(a.astype(int) - b).mean() for a, b in zip(back, frames, strict=True)])
    assert error < 8  # H.264 is lossy, not another picture
    assert [p.name for p in tmp_path.iterdir()] == ["v.mp4"]  # no temporary left


def test_gif_reads_back_with_every_frame_at_the_stated_rate(rendered, tmp_path):
    frames, _ = rendered
    path = video.write(frames, tmp_path / "v.gif", fps=10)
    with Image.open(path) as gif:
        assert gif.n_frames == len(frames) and gif.size == (128, 96)
        assert gif.info["duration"] == 100  # ms per frame at 10 fps
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"), dtype=int)
    assert np.abs(first - frames[0]).mean() < 8  # a palette, not another picture


def test_bad_videos_are_refused_before_anything_is_written(rendered, tmp_path):
    frames, _ = rendered
    with pytest.raises(StorageError, match=r"\.avi.*\.mp4 or \.gif"):
        video.write(frames, tmp_path / "v.avi")
    with pytest.raises(ValueError, match="no frames"):
        video.write([], tmp_path / "v.mp4")
    with pytest.raises(ValueError, match="one size"):
        video.write([frames[0], frames[0][:50]], tmp_path / "v.mp4")
    with pytest.raises(ValueError, match="fps"):
        video.rollout_frames(env.load("gazebo", seed=0), controllers.PID(), fps=0)
    assert not list(tmp_path.iterdir())


def test_an_interrupted_write_leaves_no_file(rendered, tmp_path, monkeypatch):
    frames, _ = rendered
    real = imageio_ffmpeg.write_frames

    class Interrupted:
        """ffmpeg's writer, interrupted at the third frame (as by Ctrl-C)."""

        def __init__(self, *args, **kwargs):
            self.writer, self.sent = real(*args, **kwargs), 0

        def send(self, frame):
            if frame is not None:
                self.sent += 1
                if self.sent == 3:
                    raise KeyboardInterrupt
            return self.writer.send(frame)

        def close(self):
            self.writer.close()

    monkeypatch.setattr(video.imageio_ffmpeg, "write_frames", Interrupted)
    with pytest.raises(KeyboardInterrupt):
        video.write(frames, tmp_path / "v.mp4")
    assert not list(tmp_path.iterdir())


def test_greedy_video_of_a_trained_run(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.RESULTS_ENV, str(tmp_path))
    run = spec_mod.RunSpec.make("qlearning", "gazebo", 3, 0, {"max_iterations": 40}, alpha=0.7)
    sweep.run_sweep([run], executor="local", workers=1, progress=False)
    path = video.greedy_video(run, fps=10, speed=0.5, size=(48, 64))
    assert path == tmp_path / "videos" / "qlearning_alpha_0.7_gazebo_seed0.mp4"
    reader = imageio_ffmpeg.read_frames(str(path))
    assert tuple(next(reader)["size"]) == (64, 48)
    n = sum(1 for _ in reader)
    assert n >= 2 and math.isfinite(n)
