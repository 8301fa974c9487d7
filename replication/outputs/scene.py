"""The robot in 3D for a recording: its shapes, the poses a rollout captures, its floor.

A policy's 3D entities (``<policy>`` is one entity path, see
:func:`replication.outputs.recording.entity_name`):

* ``<policy>/robot/{chassis,left_wheel,right_wheel}`` -- a box and two cylinders of the
  MJCF's sizes (static), posed from the simulated geom poses (world coordinates);
* ``<policy>/limits`` -- two red lines at +-limit from the upright through the axle, posed
  with the axle and the robot's yaw;
* ``<policy>/limits/view`` -- an invisible box riding with the axle, which the 3D eye tracks;
* ``<policy>/floor`` -- a floor under everywhere the policy's robot went.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import rerun as rr

#: Geoms drawn in 3D, by MJCF name.
ROBOT_GEOMS = ("chassis", "left_wheel", "right_wheel")
#: The floor reaches this far beyond everywhere a policy's robot went, m.
FLOOR_MARGIN = 0.5
#: Length of the limit lines in 3D, from the axle, m.
LIMIT_LINE_LENGTH = 0.3
#: The 3D eye's offset from the robot's first chassis position (side view from -y), m.
EYE_OFFSET = (0.45, -1.0, 0.3)
#: Half sizes of the invisible box the eye tracks (``<policy>/limits/view``, moving with the
#: axle), m. Rerun's viewer puts a tracking eye at 1.5 bounding-sphere radii of the tracked
#: entity (``re_view_spatial/src/eye.rs``, ``handle_tracking_entity``): tracking the 0.1 m
#: chassis itself put the eye inside it. This box sets the distance to about 1.2 m.
VIEW_HALF_SIZES = (0.5, 0.5, 0.35)
#: The pitch limit's colour, in 3D and in the pitch plot.
LIMIT_COLOR = (220, 50, 47)
GEOM_COLORS = {"chassis": (51, 115, 204), "left_wheel": (31, 31, 31), "right_wheel": (31, 31, 31)}
FLOOR_COLOR = (205, 205, 200)

#: One captured pose: (iteration, geom positions (3, 3), geom quaternions wxyz (3, 4)).
Pose = tuple[int, np.ndarray, np.ndarray]


class Capture:
    """A rollout's ``on_step`` callback that keeps the robot's poses and camera frames.

    Poses are computed from ``qpos`` on a scratch ``MjData`` (forward kinematics only), so
    capturing never changes the simulation.
    """

    def __init__(
        self,
        e,
        pose_every: int,
        camera_every: int = 0,
        camera_size: tuple[int, int] = (120, 160),
        camera: str = "tracking",
    ):
        """Args:
        e: the environment the rollout runs in.
        pose_every: keep a pose every this many iterations (and the first and last).
        camera_every: keep a camera frame every this many iterations (0: none).
        camera_size: (height, width) of the frames.
        camera: the MJCF camera the frames come from.
        """
        self.model = e.physics.model.ptr
        self.scratch = mujoco.MjData(self.model)
        self.geom_ids = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ROBOT_GEOMS
        ]
        self.pose_every, self.camera_every = pose_every, camera_every
        self.camera_size, self.camera = camera_size, camera
        self.poses: list[Pose] = []
        self.frames: list[tuple[int, np.ndarray]] = []

    def __call__(self, env, row: dict[str, Any]) -> None:
        i = row["iteration"]
        if i == 1 or i % self.pose_every == 0 or row["terminated"] or row["truncated"]:
            self.scratch.qpos[:] = env.physics.data.qpos
            mujoco.mj_kinematics(self.model, self.scratch)
            quats = np.empty((len(self.geom_ids), 4))
            for k, g in enumerate(self.geom_ids):
                mujoco.mju_mat2Quat(quats[k], self.scratch.geom_xmat[g])
            self.poses.append((i, self.scratch.geom_xpos[self.geom_ids].copy(), quats))
        if self.camera_every and (i == 1 or i % self.camera_every == 0):
            h, w = self.camera_size
            self.frames.append((i, env.physics.render(h, w, camera_id=self.camera)))


def log_robot(rec: rr.RecordingStream, ent: str, e, limit: float) -> None:
    """Logs a policy's static 3D entities: the robot's shapes, the limit lines, the view box."""
    sizes = e.physics.named.model.geom_size
    hx, hy, hz = (float(v) for v in sizes["chassis"])
    rec.log(
        f"{ent}/robot/chassis",
        rr.Boxes3D(half_sizes=[[hx, hy, hz]], colors=[GEOM_COLORS["chassis"]], fill_mode="solid"),
        static=True,
    )
    for wheel in ("left_wheel", "right_wheel"):
        radius, half_length = (float(v) for v in sizes[wheel][:2])
        # A MuJoCo cylinder's axis is its geom frame's z; so is Rerun's default.
        rec.log(
            f"{ent}/robot/{wheel}",
            rr.Cylinders3D(
                lengths=[2 * half_length],
                radii=[radius],
                colors=[GEOM_COLORS[wheel]],
                fill_mode="solid",
            ),
            static=True,
        )
    a, r = math.radians(limit), LIMIT_LINE_LENGTH
    rec.log(
        f"{ent}/limits",
        rr.LineStrips3D(
            [[[0.0, 0.0, 0.0], [k * r * math.sin(a), 0.0, r * math.cos(a)]] for k in (1, -1)],
            colors=[LIMIT_COLOR, LIMIT_COLOR],
            radii=[0.002, 0.002],  # unlabelled: a label sits on the chassis
        ),
        static=True,
    )
    hx, hy, hz = VIEW_HALF_SIZES
    corners = [
        [sx * hx, sy * hy, hz + sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)
    ]
    rec.log(  # what the eye tracks: points too small to see, spanning a view
        f"{ent}/limits/view",
        rr.Points3D(corners, radii=[1e-4] * len(corners), colors=[(0, 0, 0, 0)] * len(corners)),
        static=True,
    )


def _xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def axle_frames(poses: Sequence[Pose]) -> tuple[np.ndarray, np.ndarray]:
    """Per pose, the wheels' midpoint and the robot's yaw (from the wheel axis) as xyzw quaternions."""
    left = np.stack([p[1][ROBOT_GEOMS.index("left_wheel")] for p in poses])
    right = np.stack([p[1][ROBOT_GEOMS.index("right_wheel")] for p in poses])
    axis = left - right
    yaw = np.arctan2(axis[:, 1], axis[:, 0]) - math.pi / 2  # left wheel at +y: yaw 0
    quat = np.zeros((len(poses), 4))
    quat[:, 2] = np.sin(yaw / 2)
    quat[:, 3] = np.cos(yaw / 2)
    return (left + right) / 2, quat


def log_poses(
    rec: rr.RecordingStream, ent: str, poses: Sequence[Pose], indexes: list[rr.TimeColumn]
) -> None:
    """Logs captured poses: each geom's transform, and the limit lines' (axle and yaw)."""
    for k, geom in enumerate(ROBOT_GEOMS):
        pos = np.stack([p[1][k] for p in poses])
        quat = _xyzw(np.stack([p[2][k] for p in poses]))
        rec.send_columns(
            f"{ent}/robot/{geom}",
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
        )
    axle, yaw = axle_frames(poses)
    rec.send_columns(
        f"{ent}/limits",
        indexes=indexes,
        columns=rr.Transform3D.columns(translation=axle, quaternion=yaw),
    )


def floor_bounds(
    poses: Sequence[Pose], bounds: tuple[np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, np.ndarray]:
    """The (x, y) box of every geom position in ``poses``, grown from ``bounds`` if given."""
    points = np.concatenate([np.stack(p[1]) for p in poses])
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    if bounds is not None:
        lo, hi = np.minimum(lo, bounds[0]), np.maximum(hi, bounds[1])
    return lo, hi


def log_floor(rec: rr.RecordingStream, ent: str, bounds: tuple[np.ndarray, np.ndarray]) -> None:
    """(Re)logs the policy's floor: a thin box :data:`FLOOR_MARGIN` beyond ``bounds``."""
    lo, hi = bounds
    centre = (lo + hi) / 2
    half = (hi - lo) / 2 + FLOOR_MARGIN
    rec.log(
        f"{ent}/floor",
        rr.Boxes3D(
            half_sizes=[[half[0], half[1], 0.002]],
            centers=[[centre[0], centre[1], -0.003]],  # top just below z = 0
            colors=[FLOOR_COLOR],
            fill_mode="solid",
        ),
        static=True,
    )
