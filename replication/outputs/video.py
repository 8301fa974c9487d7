"""A greedy rollout as a video: MuJoCo's offscreen renderer, frame by frame, into an MP4 or a GIF.

``policy + environment -> frames -> file``::

    frames, table = video.rollout_frames(e, policy, seed=0, title="Q-learning α 0.7 · gazebo")
    video.write(frames, "rollout.mp4")          # H.264 (imageio-ffmpeg's own ffmpeg)
    video.greedy_video(spec)                    # a trained run: results/videos/<name>.mp4

Frames come from the MJCF's ``tracking`` camera (a side view that follows the robot) through
``mujoco.Renderer`` (headless with ``MUJOCO_GL=egl``), one every :data:`SPEED` / :data:`FPS`
seconds of simulated time (slow motion: a 2000-iteration episode of ``gazebo``, about 3.5 s
simulated, plays in about 14 s), each captioned with the policy, the iteration and the
true pitch. The file is written under a temporary name and renamed when complete
(:mod:`replication.files`). Rendering only reads the simulation: the rollout's table is
the unrecorded one's.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio_ffmpeg
import mujoco
import numpy as np
import pandas as pd
from matplotlib import font_manager
from PIL import Image, ImageDraw, ImageFont

from replication import env as env_mod
from replication import files, paths
from replication.outputs import recording
from replication.rollout import rollout as run_rollout
from replication.runs import store
from replication.validation import StorageError, fail

#: Video frames per second.
FPS = 25
#: Simulated seconds per second of video (0.25: four times slower than the simulation).
SPEED = 0.25
#: Frame size, (height, width), pixels: within the MJCF's 480 x 640 offscreen buffer, and
#: multiples of 16 (H.264's macro blocks).
SIZE = (240, 320)
#: The writers, by file suffix.
SUFFIXES = (".mp4", ".gif")


class _Frames:
    """A rollout's ``on_step`` callback that renders a captioned frame every ``every`` s."""

    def __init__(self, e, size: tuple[int, int], camera: str, every: float, title: str):
        self.renderer = mujoco.Renderer(e.physics.model.ptr, *size)
        self.camera, self.every, self.title = camera, every, title
        self.next_time = 0.0
        self.frames: list[np.ndarray] = []
        # DejaVu Sans (matplotlib's own font file) has the Greek letters of the captions.
        self.font = ImageFont.truetype(font_manager.findfont("DejaVu Sans"), 12)

    def __call__(self, env, row: dict[str, Any]) -> None:
        if row["time_s"] + 1e-12 < self.next_time and not (row["terminated"] or row["truncated"]):
            return
        self.renderer.update_scene(env.physics.data.ptr, camera=self.camera)
        image = Image.fromarray(self.renderer.render())
        draw = ImageDraw.Draw(image)
        draw.text((6, 4), self.title, fill=(255, 255, 255), font=self.font)
        draw.text(
            (6, 20),
            f"iteration {row['iteration']}  t {row['time_s']:.3f} s  "
            f"pitch {row['pitch_true_deg']:+.2f} deg",
            fill=(255, 255, 255),
            font=self.font,
        )
        self.frames.append(np.asarray(image))
        self.next_time += self.every

    def close(self) -> None:
        self.renderer.close()


def rollout_frames(
    e,
    policy,
    seed: int | None = None,
    iterations: int | None = None,
    title: str = "",
    fps: int = FPS,
    speed: float = SPEED,
    size: tuple[int, int] = SIZE,
    camera: str = "tracking",
) -> tuple[list[np.ndarray], pd.DataFrame]:
    """Runs one episode of ``policy`` in ``e`` and renders it.

    Args:
        e: the environment.
        policy: a :class:`replication.rollout.Policy`.
        seed: reseeds the environment first (see :func:`replication.rollout.rollout`).
        iterations: the iteration cap (default the scenario's).
        title: the caption's first line.
        fps: frames per second of the video the frames are for.
        speed: simulated seconds per second of video.
        size: (height, width) of each frame.
        camera: the MJCF camera.

    Returns:
        ``(frames, table)``: RGB ``uint8`` arrays of ``size``, the first after the first
        iteration, then one per ``speed / fps`` simulated seconds and one after the last
        iteration; and the rollout's table.
    """
    if fps < 1 or not speed > 0:
        raise ValueError(f"fps must be >= 1 and speed > 0, got {fps!r} and {speed!r}")
    capture = _Frames(e, size, camera, speed / fps, title)
    try:
        table = run_rollout(e, policy, iterations=iterations, seed=seed, on_step=capture)
    finally:
        capture.close()
    return capture.frames, table


def write(frames: Sequence[np.ndarray], path: str | Path, fps: int = FPS) -> Path:
    """Writes ``frames`` (RGB ``uint8``, one size) to ``path`` atomically: an ``.mp4`` (H.264,
    yuv420p) or an animated ``.gif``. Returns ``path``."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        fail(StorageError, "video file suffix", path.suffix, " or ".join(SUFFIXES), what="video")
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    shape = frames[0].shape
    if len(shape) != 3 or shape[2] != 3 or any(f.shape != shape for f in frames):
        raise ValueError(f"frames must be RGB images of one size, got shapes {shape} and others")
    with files.atomic_path(path) as tmp:
        if path.suffix.lower() == ".gif":
            images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
            images[0].save(
                tmp,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=round(1000 / fps),
                loop=0,
            )
        else:
            writer = imageio_ffmpeg.write_frames(
                str(tmp), (shape[1], shape[0]), fps=fps, quality=7, macro_block_size=16
            )
            try:
                writer.send(None)  # start ffmpeg
                for f in frames:
                    writer.send(np.ascontiguousarray(f, dtype=np.uint8))
            finally:
                writer.close()  # ffmpeg ends; on an error the temporary is then removed
    return path


def video_name(spec) -> str:
    """A trained run's video name: ``qlearning_alpha_0.7_gazebo_seed0``."""
    cfg = spec.agent
    net = f"_{cfg.hidden_label}_gamma_{cfg.gamma:g}" if spec.kind == "dqn" else ""
    return recording.entity_part(
        f"{spec.kind}{net}_alpha_{cfg.alpha:g}_{spec.scenario_name}_seed{spec.seed}"
    )


def greedy_video(
    spec,
    path: str | Path | None = None,
    runs_root: str | Path | None = None,
    suffix: str = ".mp4",
    **options,
) -> Path:
    """Renders the greedy policy of a finished run on its own scenario and seed.

    Args:
        spec: a :class:`replication.runs.spec.RunSpec` whose run is in the store.
        path: the file (default ``videos/<video_name(spec)><suffix>`` of the results tree).
        runs_root: the runs directory (default ``results/runs``).
        suffix: ``.mp4`` or ``.gif``, when ``path`` is not given.
        **options: passed to :func:`rollout_frames` (``fps``, ``speed``, ``size``, ...).

    Returns:
        The path written.
    """
    policy = store.load_policy(spec, runs_root)
    e = env_mod.load(spec.scenario, seed=int(spec.seed))
    title = recording.with_scenario(recording.spec_label(spec), spec.scenario_name)
    frames, _ = rollout_frames(e, policy, seed=int(spec.seed), title=title, **options)
    path = Path(path) if path is not None else paths.videos() / (video_name(spec) + suffix)
    return write(frames, path, fps=options.get("fps", FPS))
