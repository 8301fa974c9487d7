"""Fig. 2: offscreen MuJoCo renders of the robot (EGL), in place of the paper's Gazebo
picture."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import mujoco
import numpy as np
import pandas as pd

from replication import env as env_mod
from replication.outputs.figures import style


def render_free_camera(
    physics,
    height: int = 480,
    width: int = 640,
    azimuth: float = 135.0,
    elevation: float = -15.0,
    distance: float = 0.55,
) -> np.ndarray:
    """An RGB image from a free camera looking at the chassis (``mujoco.Renderer``, EGL)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = physics.named.data.xpos["chassis"]
    cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance
    with mujoco.Renderer(physics.model.ptr, height, width) as renderer:
        renderer.update_scene(physics.data.ptr, camera=cam)
        return renderer.render().copy()


def robot_render(
    scenario: str = "learnable",
    seed: int = 0,
    height: int = 480,
    width: int = 640,
    cameras: Sequence[str] = ("free", "side"),
) -> tuple[plt.Figure, pd.DataFrame, list[np.ndarray]]:
    """Fig. 2: offscreen MuJoCo renders of the robot at its initial pose (EGL).

    Args:
        scenario: the scenario whose model is rendered.
        seed: draws the initial tilt.
        height, width: image size (at most the MJCF's offscreen buffer, 480 x 640).
        cameras: ``free`` (an oblique view of the chassis) and/or MJCF cameras
            (``side``, ``tracking``).

    Returns:
        ``(figure, geoms, images)``: the geoms drawn (scenario, name, type, size) and the
        raw images.
    """
    e = env_mod.load(scenario, seed=seed)
    e.reset_reading()
    mujoco.mj_forward(e.physics.model.ptr, e.physics.data.ptr)
    images = [
        render_free_camera(e.physics, height, width)
        if c == "free"
        else e.physics.render(height, width, camera_id=c)
        for c in cameras
    ]
    style.setup()
    fig, axes = plt.subplots(1, len(images), figsize=(4.8 * len(images), 3.8), squeeze=False)
    for ax, img, cam in zip(axes[0], images, cameras, strict=True):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"camera '{cam}'", fontsize=8)
    fig.suptitle(
        style.title(
            "Fig. 2",
            "MuJoCo model",
            e.scenario.name,
            details=(f"initial pitch {e.physics.pitch():.2f}°",),
        )
    )
    m = e.physics.named.model
    geoms = pd.DataFrame(
        [
            {
                "scenario": e.scenario.name,
                "geom": g,
                "type": int(m.geom_type[g]),
                "size_0": float(m.geom_size[g][0]),
                "size_1": float(m.geom_size[g][1]),
                "size_2": float(m.geom_size[g][2]),
            }
            for g in ("chassis", "left_wheel", "right_wheel")
        ]
    )
    return fig, geoms, images
