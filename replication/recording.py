"""Rerun recordings: greedy rollouts of trained agents and controllers, and learning curves.

A :class:`Recording` writes one ``.rrd`` file (``rr.RecordingStream(...).save(path)``, no
viewer needed; open it with ``make view RRD=path``). Every rollout is logged under one
entity per policy:

* ``<policy>/robot/{chassis,left_wheel,right_wheel}`` -- the robot in 3D: a box and two
  cylinders of the MJCF's sizes, posed every ``pose_every`` iterations from the simulated
  geom poses (world coordinates: the robot is where the simulation put it);
* ``<policy>/limits`` -- the pitch limit in 3D: two red lines at +-limit from the upright,
  through the axle, riding with the wheels (posed with the robot, yaw only);
* ``<policy>/floor`` -- a floor under everywhere the policy's robot went (0.5 m around);
* ``<policy>/pitch_deg``, ``pitch_limit_deg`` (+-limit, true-pitch degrees, at each
  episode's first and last iteration), ``pitch_reading``, ``pitch_rate_deg_s``,
  ``command_m_s``, ``wheel_speed`` (left, right; rad/s), ``base_speed``, ``reward``,
  ``episode``, and ``q_values`` (one series per action) when the policy has them;
* ``<policy>/events`` -- a text log line at each episode's start and end;
* ``<policy>/camera`` -- optionally, a JPEG frame from MuJoCo's offscreen renderer every
  ``camera_every`` iterations.

Timelines: ``iteration`` (sequence) and ``sim_time`` (duration, s), both continuing
across a policy's episodes, so consecutive episodes play back one after the other.
Learning curves (:meth:`Recording.learning_curves`) go on an ``episode`` timeline under
``learning/<configuration>/seed_<s>/``.

A policy's name may have two levels, ``<group>/<policy>`` (notebook 05: learner, then
scenario variant); each level is one entity-path part.

Scalars and poses are sent column-wise (``rr.send_columns``): a 2000-iteration rollout
costs tens of kilobytes.

**Blueprint.** When the recording closes complete, :meth:`Recording.blueprint` lays out the
viewer (``rerun.blueprint``): a tab per policy (per group, then per policy, for two-level
names) with a large 3D view of that policy's robot only, its floor and its limit lines,
the eye following the chassis; the camera frames in a 2D view beside it when logged; and
time series of pitch with its limit lines, command and base speed, wheel speeds and the Q
values. A last tab holds the learning curves (``episode`` timeline). The blueprint is sent
into the ``.rrd`` and saved beside it as ``<name>.rbl`` (both written atomically).
"""

from __future__ import annotations

import errno
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from replication import env as env_mod
from replication import files
from replication.rollout import rollout as run_rollout
from replication.runs import store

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
LIMIT_COLOR = (220, 50, 47)
_COLORS = {"chassis": (51, 115, 204), "left_wheel": (31, 31, 31), "right_wheel": (31, 31, 31)}
_SCALARS = (
    ("pitch_deg", "pitch_true_deg"),
    ("pitch_reading", "pitch_reading"),
    ("pitch_rate_deg_s", "pitch_rate_deg_s"),
    ("command_m_s", "command_m_s"),
    ("base_speed", "base_speed"),
    ("reward", "reward"),
)


_SERIES_NAMES = {
    "pitch_deg": "true pitch",
    "command_m_s": "command",
    "base_speed": "base speed",
    "pitch_rate_deg_s": "pitch rate",
}


def entity_part(name: str) -> str:
    """A label as one entity-path part: letters, digits, ``_ . -`` (others become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", str(name)).strip("_") or "_"


def entity_name(name: str) -> str:
    """A policy name as an entity path: each ``/``-separated level one :func:`entity_part`."""
    return "/".join(entity_part(p) for p in str(name).split("/") if p.strip()) or "_"


def _quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _axle_frames(
    poses: Sequence[tuple[int, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray]:
    """Per pose, the wheels' midpoint and the robot's yaw (from the wheel axis) as xyzw quaternions."""
    left = np.stack([p[1][ROBOT_GEOMS.index("left_wheel")] for p in poses])
    right = np.stack([p[1][ROBOT_GEOMS.index("right_wheel")] for p in poses])
    axis = left - right
    yaw = np.arctan2(axis[:, 1], axis[:, 0]) - math.pi / 2  # left wheel at +y: yaw 0
    quat = np.zeros((len(poses), 4))
    quat[:, 2] = np.sin(yaw / 2)
    quat[:, 3] = np.cos(yaw / 2)
    return (left + right) / 2, quat


class Recording:
    """One ``.rrd`` file of rollouts and learning curves (a context manager)."""

    def __init__(
        self,
        path: str | Path,
        application_id: str = "replication",
        recording_id: str | None = None,
        pose_every: int = 5,
        camera_every: int = 0,
        camera_size: tuple[int, int] = (120, 160),
        camera: str = "tracking",
    ):
        """Opens the file sink.

        Args:
            path: the ``.rrd`` to write (parents are created).
            application_id: Rerun application id (groups recordings in the viewer).
            recording_id: default: the file's stem (stable across reruns).
            pose_every: log the 3D poses every this many iterations.
            camera_every: log a camera frame every this many iterations (0: none).
            camera_size: (height, width) of the camera frames.
            camera: MJCF camera name (``side`` or ``tracking``).
        """
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if pose_every < 1 or camera_every < 0:
            raise ValueError("pose_every must be >= 1 and camera_every >= 0")
        self.pose_every = int(pose_every)
        self.camera_every = int(camera_every)
        self.camera_size = camera_size
        self.camera = camera
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id or self.path.stem)
        self._file = files.AtomicFile(self.path)  # renamed onto path when closed complete
        self.rec.save(str(self._file.tmp))
        self.application_id = application_id
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._cursor: dict[
            str, tuple[int, float, int]
        ] = {}  # entity -> (iteration, time, episodes)
        self._policies: dict[str, dict[str, Any]] = {}  # entity -> what the blueprint shows
        self._curves: list[tuple[str, bool]] = []  # (curve entity, moving average?) per run
        self._closed = False

    # --- context manager ----------------------------------------------------------------
    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(complete=exc_type is None)

    @property
    def blueprint_path(self) -> Path:
        """The blueprint file beside the recording: ``<name>.rbl``."""
        return self.path.with_suffix(".rbl")

    def close(self, complete: bool = True) -> None:
        """Flushes and closes the file: if ``complete``, sends :meth:`blueprint` into it,
        renames the recording onto :attr:`path`, then saves the blueprint as
        :attr:`blueprint_path` (never a blueprint without its recording); else removes it
        (an interrupted recording never sits under the final name).

        Raises:
            OSError: naming :attr:`path` when the recording could not be written (a full
                disk); its temporary file is removed.
        """
        if self._closed:
            return
        self._closed = True
        try:
            bp = self.blueprint() if complete else None
            if bp is not None:
                self.rec.send_blueprint(bp, make_active=True, make_default=True)
        except BaseException:
            self._end(commit=False)
            raise
        self._end(commit=complete)
        if bp is not None:
            with files.atomic_path(self.blueprint_path) as tmp:
                bp.save(self.application_id, tmp)

    def _end(self, commit: bool) -> None:
        """Flushes and closes the sink, then renames the recording onto its path or removes it."""
        try:
            self.rec.flush()
            self.rec.disconnect()
        except RuntimeError as err:  # rerun's file writer failed (a full disk...)
            self._file.discard()
            why = f"the recording could not be written ({err})"
            raise OSError(errno.EIO, why, str(self.path)) from err
        except BaseException:
            self._file.discard()
            raise
        if commit:
            self._file.commit()
        else:
            self._file.discard()

    # --- rollouts -----------------------------------------------------------------------
    def rollout(
        self, entity: str, e, policy, seed: int | None = None, iterations: int | None = None
    ) -> pd.DataFrame:
        """Runs one episode of ``policy`` in ``e`` (``replication.rollout.rollout``) and logs it.

        Returns:
            The rollout table (the same as an unrecorded rollout: recording only reads).
        """
        model = e.physics.model.ptr
        scratch = mujoco.MjData(model)
        geom_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ROBOT_GEOMS]
        poses: list[tuple[int, np.ndarray, np.ndarray]] = []
        frames: list[tuple[int, np.ndarray]] = []
        quat = np.empty(4)

        def capture(env, row: dict[str, Any]) -> None:
            i = row["iteration"]
            if i == 1 or i % self.pose_every == 0 or row["terminated"] or row["truncated"]:
                scratch.qpos[:] = env.physics.data.qpos
                mujoco.mj_kinematics(model, scratch)
                pos = scratch.geom_xpos[geom_ids].copy()
                quats = np.empty((len(geom_ids), 4))
                for k, g in enumerate(geom_ids):
                    mujoco.mju_mat2Quat(quat, scratch.geom_xmat[g])
                    quats[k] = quat
                poses.append((i, pos, quats))
            if self.camera_every and (i == 1 or i % self.camera_every == 0):
                h, w = self.camera_size
                frames.append((i, env.physics.render(h, w, camera_id=self.camera)))

        table = run_rollout(e, policy, iterations=iterations, seed=seed, on_step=capture)
        actions = getattr(getattr(policy, "cfg", None), "actions", None)
        self.log_rollout(entity, table, e, poses=poses, frames=frames, seed=seed, actions=actions)
        return table

    def _static_robot(self, ent: str, e) -> None:
        sizes = e.physics.named.model.geom_size
        hx, hy, hz = (float(v) for v in sizes["chassis"])
        self.rec.log(
            f"{ent}/robot/chassis",
            rr.Boxes3D(half_sizes=[[hx, hy, hz]], colors=[_COLORS["chassis"]], fill_mode="solid"),
            static=True,
        )
        for wheel in ("left_wheel", "right_wheel"):
            radius, half_length = (float(v) for v in sizes[wheel][:2])
            # A MuJoCo cylinder's axis is its geom frame's z; so is Rerun's default.
            self.rec.log(
                f"{ent}/robot/{wheel}",
                rr.Cylinders3D(
                    lengths=[2 * half_length],
                    radii=[radius],
                    colors=[_COLORS[wheel]],
                    fill_mode="solid",
                ),
                static=True,
            )
        self.rec.log(f"{ent}/wheel_speed", rr.SeriesLines(names=["left", "right"]), static=True)
        for name, label in _SERIES_NAMES.items():
            self.rec.log(f"{ent}/{name}", rr.SeriesLines(names=[label]), static=True)
        limit = env_mod.true_pitch_limit(e.scenario)
        self.rec.log(
            f"{ent}/pitch_limit_deg",
            rr.SeriesLines(
                names=[f"+{limit:.3g}° limit", f"-{limit:.3g}° limit"],
                colors=[LIMIT_COLOR, LIMIT_COLOR],
                widths=[1.0, 1.0],
            ),
            static=True,
        )
        a, r = math.radians(limit), LIMIT_LINE_LENGTH
        self.rec.log(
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
        self.rec.log(  # what the eye tracks: points too small to see, spanning a view
            f"{ent}/limits/view",
            rr.Points3D(corners, radii=[1e-4] * len(corners), colors=[(0, 0, 0, 0)] * len(corners)),
            static=True,
        )
        self._policies[ent] = {"limit": limit, "q": False, "camera": False, "bounds": None}

    def log_rollout(
        self,
        entity: str,
        table: pd.DataFrame,
        e,
        poses: Sequence[tuple[int, np.ndarray, np.ndarray]] = (),
        frames: Sequence[tuple[int, np.ndarray]] = (),
        seed: int | None = None,
        actions: Sequence[float] | None = None,
    ) -> None:
        """Logs a rollout table (and captured poses and frames) as the entity's next episode."""
        ent = entity_name(entity)
        if ent not in self._cursor:
            self._static_robot(ent, e)
            if "q_values" in table.columns and actions is not None:
                names = [f"v={a:g}" for a in actions]
                self.rec.log(f"{ent}/q_values", rr.SeriesLines(names=names), static=True)
            self._cursor[ent] = (0, 0.0, 0)
        info = self._policies[ent]
        it0, t0, episode = self._cursor[ent]
        n = len(table)
        if n == 0:
            return
        it = it0 + table["iteration"].to_numpy(dtype=np.int64)
        t = t0 + table["time_s"].to_numpy(dtype=np.float64)
        idx = [rr.TimeColumn("iteration", sequence=it), rr.TimeColumn("sim_time", duration=t)]
        for name, col in _SCALARS:
            self.rec.send_columns(
                f"{ent}/{name}",
                indexes=idx,
                columns=rr.Scalars.columns(scalars=table[col].to_numpy(dtype=np.float64)),
            )
        wheels = table[["wheel_speed_left", "wheel_speed_right"]].to_numpy(dtype=np.float64)
        self.rec.send_columns(
            f"{ent}/wheel_speed", indexes=idx, columns=rr.Scalars.columns(scalars=wheels)
        )
        self.rec.send_columns(
            f"{ent}/episode",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=np.full(n, float(episode))),
        )
        limit = info["limit"]
        ends = [0, n - 1] if n > 1 else [0]
        self.rec.send_columns(
            f"{ent}/pitch_limit_deg",
            indexes=[
                rr.TimeColumn("iteration", sequence=it[ends]),
                rr.TimeColumn("sim_time", duration=t[ends]),
            ],
            columns=rr.Scalars.columns(scalars=np.array([[limit, -limit]] * len(ends))),
        )
        if "q_values" in table.columns:
            q = np.stack([np.asarray(v, dtype=np.float64) for v in table["q_values"]])
            self.rec.send_columns(
                f"{ent}/q_values", indexes=idx, columns=rr.Scalars.columns(scalars=q)
            )
            info["q"] = True
        if poses:
            p_it = np.array([p[0] for p in poses], dtype=np.int64)
            p_t = t0 + table.set_index("iteration").loc[p_it, "time_s"].to_numpy(dtype=np.float64)
            p_idx = [
                rr.TimeColumn("iteration", sequence=it0 + p_it),
                rr.TimeColumn("sim_time", duration=p_t),
            ]
            for k, geom in enumerate(ROBOT_GEOMS):
                pos = np.stack([p[1][k] for p in poses])
                quat = _quat_wxyz_to_xyzw(np.stack([p[2][k] for p in poses]))
                self.rec.send_columns(
                    f"{ent}/robot/{geom}",
                    indexes=p_idx,
                    columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
                )
            axle, yaw = _axle_frames(poses)
            self.rec.send_columns(
                f"{ent}/limits",
                indexes=p_idx,
                columns=rr.Transform3D.columns(translation=axle, quaternion=yaw),
            )
            self._floor(ent, np.concatenate([np.stack(p[1]) for p in poses]), poses[0][1][0])
        for i, img in frames:
            self.rec.set_time("iteration", sequence=int(it0 + i))
            self.rec.set_time("sim_time", duration=float(t0 + table["time_s"].iloc[i - 1]))
            self.rec.log(f"{ent}/camera", rr.Image(img).compress(jpeg_quality=70))
            info["camera"] = True
        # Episode boundaries.
        last = table.iloc[-1]
        initial = table.attrs.get("initial_reading", math.nan)
        self.rec.set_time("iteration", sequence=int(it0))
        self.rec.set_time("sim_time", duration=float(t0))
        self.rec.log(
            f"{ent}/events",
            rr.TextLog(
                f"episode {episode} start (seed {seed}): initial reading {initial:.3f}",
                level="INFO",
            ),
        )
        end = "left the limit" if bool(last["terminated"]) else "reached the cap"
        self.rec.set_time("iteration", sequence=int(it0 + last["iteration"]))
        self.rec.set_time("sim_time", duration=float(t0 + last["time_s"]))
        self.rec.log(
            f"{ent}/events",
            rr.TextLog(
                f"episode {episode} end: {end} after {int(last['iteration'])} iterations "
                f"({float(last['time_s']):.3f} s)",
                level="WARN" if bool(last["terminated"]) else "INFO",
            ),
        )
        self.rec.reset_time()
        self._cursor[ent] = (int(it[-1]), float(t[-1]), episode + 1)

    def _floor(self, ent: str, points: np.ndarray, first_chassis: np.ndarray) -> None:
        """(Re)logs the policy's floor: a thin box under every point its robot has been."""
        info = self._policies[ent]
        lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
        if info["bounds"] is not None:
            lo = np.minimum(lo, info["bounds"][0])
            hi = np.maximum(hi, info["bounds"][1])
        else:
            info["start"] = np.asarray(first_chassis, dtype=np.float64)
        info["bounds"] = (lo, hi)
        centre = (lo + hi) / 2
        half = (hi - lo) / 2 + FLOOR_MARGIN
        self.rec.log(
            f"{ent}/floor",
            rr.Boxes3D(
                half_sizes=[[half[0], half[1], 0.002]],
                centers=[[centre[0], centre[1], -0.003]],  # top just below z = 0
                colors=[(205, 205, 200)],
                fill_mode="solid",
            ),
            static=True,
        )

    # --- learning curves ----------------------------------------------------------------
    def learning_curves(
        self,
        table: pd.DataFrame,
        group: Sequence[str] = ("kind", "hidden", "gamma", "scenario", "overrides", "alpha"),
        root: str = "learning",
        moving_average: int = 100,
    ) -> int:
        """Logs return, length and epsilon per episode of every run in a tidy sweep table.

        Args:
            table: a table of :func:`replication.runs.sweep.run_sweep` (or ``load_table``).
            group: config columns that name a curve (seeds become sub-entities).
            root: entity prefix.
            moving_average: also log the authors' moving average of the return over this
                many episodes (0: off).

        Returns:
            The number of runs logged.
        """
        cols = [c for c in group if c in table.columns]
        n = 0
        by = ["key", "variant"] if "variant" in table else ["key"]  # one run, two labels
        for _key, run in table.groupby(by, sort=False):
            first = run.iloc[0]
            parts = []
            for c in cols:
                v = first[c]
                if v in ("", None) or (isinstance(v, float) and math.isnan(v)):
                    continue
                parts.append(entity_part(f"{c}_{v:g}" if isinstance(v, float) else f"{v}"))
            seed = int(first["seed"])
            base = "/".join([root, *parts, f"seed_{seed}"])
            self._curves.append((base, bool(moving_average)))
            idx = [rr.TimeColumn("episode", sequence=run["episode"].to_numpy(dtype=np.int64))]
            ret = run["return"].to_numpy(dtype=np.float64)
            for leaf in ("return", "return_ma"):
                self.rec.log(f"{base}/{leaf}", rr.SeriesLines(names=[f"seed {seed}"]), static=True)
            self.rec.send_columns(
                f"{base}/return", indexes=idx, columns=rr.Scalars.columns(scalars=ret)
            )
            if moving_average:
                ma = pd.Series(ret).rolling(moving_average, min_periods=1).mean().to_numpy()
                self.rec.send_columns(
                    f"{base}/return_ma", indexes=idx, columns=rr.Scalars.columns(scalars=ma)
                )
            self.rec.send_columns(
                f"{base}/length",
                indexes=idx,
                columns=rr.Scalars.columns(scalars=run["length"].to_numpy(dtype=np.float64)),
            )
            self.rec.send_columns(
                f"{base}/epsilon",
                indexes=idx,
                columns=rr.Scalars.columns(scalars=run["epsilon"].to_numpy(dtype=np.float64)),
            )
            n += 1
        return n

    # --- blueprint ----------------------------------------------------------------------
    def blueprint(self) -> rrb.Blueprint:
        """The viewer's layout for what was logged: a tab per policy (a tab of tabs per group
        of two-level names), then the learning curves; see the module docstring."""
        tabs: list[rrb.Container | rrb.View] = []
        groups: dict[str, list[str]] = {}
        for ent in self._policies:
            groups.setdefault(ent.split("/")[0] if "/" in ent else "", []).append(ent)
        for head, ents in groups.items():
            views = [self._policy_layout(ent) for ent in ents]
            if head:
                tabs.append(rrb.Tabs(*views, name=head))
            else:
                tabs.extend(views)
        if self._curves:
            tabs.append(self._learning_layout())
        if not tabs:  # nothing logged: let the viewer choose
            return rrb.Blueprint(auto_layout=True, auto_views=True)
        root = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs, active_tab=0)
        timeline = "sim_time" if self._policies else "episode"
        return rrb.Blueprint(
            root,
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline=timeline),
            auto_layout=False,
            auto_views=False,
        )

    def _policy_layout(self, ent: str) -> rrb.Container:
        info = self._policies[ent]
        label = ent.split("/")[-1]
        start = np.asarray(info.get("start", (0.0, 0.0, 0.1)), dtype=np.float64)
        robot = rrb.Spatial3DView(
            origin="/",
            contents=[f"+ /{ent}/robot/**", f"+ /{ent}/limits/**", f"+ /{ent}/floor"],
            name=f"{label}: robot, red lines at ±{info['limit']:.3g}° (eye follows the robot)",
            eye_controls=rrb.EyeControls3D(
                position=start + np.asarray(EYE_OFFSET),
                look_target=start,
                eye_up=[0.0, 0.0, 1.0],
                tracking_entity=f"/{ent}/limits/view",
            ),
            line_grid=rrb.LineGrid3D(
                visible=True, spacing=0.1, color=[110, 110, 110, 255], stroke_width=1.0
            ),
        )
        left: rrb.Container | rrb.View = robot
        if info["camera"]:
            camera = rrb.Spatial2DView(origin=f"/{ent}/camera", name=f"{label}: MuJoCo camera")
            left = rrb.Vertical(robot, camera, row_shares=[3, 1])

        def series(name: str, *leaves: str) -> rrb.TimeSeriesView:
            return rrb.TimeSeriesView(
                origin=f"/{ent}",
                contents=[f"+ $origin/{leaf}" for leaf in leaves],
                name=name,
                plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop),
            )

        plots = [
            series(f"pitch (deg), ±{info['limit']:.3g}° limit", "pitch_deg", "pitch_limit_deg"),
            series("command and base speed (m/s)", "command_m_s", "base_speed"),
            series("wheel speeds (rad/s)", "wheel_speed"),
        ]
        if info["q"]:
            plots.append(series("Q value per action", "q_values"))
        return rrb.Horizontal(left, rrb.Vertical(*plots), column_shares=[3, 2], name=label)

    def _learning_layout(self) -> rrb.Container:
        groups: dict[str, bool] = {}
        for base, ma in self._curves:
            group = base.rsplit("/", 1)[0]
            groups[group] = groups.get(group, True) and ma
        views = [
            rrb.TimeSeriesView(
                origin=f"/{group}",
                contents=[f"+ $origin/**/{'return_ma' if ma else 'return'}"],
                name=group.split("/", 1)[-1].replace("/", " · ")
                + (": return, moving average" if ma else ": return"),
                plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop),
            )
            for group, ma in groups.items()
        ]
        name = "learning curves (episode timeline)"
        if len(views) <= 6:
            return rrb.Grid(*views, grid_columns=min(3, len(views)), name=name)
        return rrb.Tabs(*views, name=name)


def greedy_rollouts(
    recording: Recording,
    specs: Sequence,
    entity: str | None = None,
    runs_root: str | Path | None = None,
    names: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Rolls out and logs the greedy policy of each trained run, on its own scenario and seed.

    Args:
        recording: where to log.
        specs: :class:`replication.runs.spec.RunSpec` of finished runs.
        entity: entity name; default per run configuration (kind, hidden, alpha).
        runs_root: the runs directory (default ``results/runs``).
        names: one entity name per spec (overrides ``entity``), e.g. ``learner/variant``.

    Returns:
        The rollout tables stacked with ``key``, ``policy`` and ``seed`` columns.
    """
    if names is not None and len(names) != len(specs):
        raise ValueError(f"{len(names)} names for {len(specs)} runs")
    frames = []
    for k, spec in enumerate(specs):
        policy = store.load_policy(spec, runs_root)
        e = env_mod.load(spec.scenario, seed=int(spec.seed))
        cfg = spec.agent
        name = (
            (names[k] if names is not None else None)
            or entity
            or (
                f"{spec.kind}"
                + (f"_{cfg.hidden_label}_g{cfg.gamma:g}" if spec.kind == "dqn" else "")
                + f"_alpha_{cfg.alpha:g}"
            )
        )
        t = recording.rollout(name, e, policy, seed=int(spec.seed))
        t = t.drop(columns=["q_values"], errors="ignore")
        t.insert(0, "seed", int(spec.seed))
        t.insert(0, "policy", name)
        t.insert(0, "key", spec.key)
        frames.append(t)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def read_component(
    path: str | Path, entity: str, component: str = "Scalars:scalars", timeline: str = "iteration"
) -> pd.DataFrame:
    """Reads one logged component of one entity back from an ``.rrd``.

    Uses ``rerun.chunk.RrdReader`` (rerun 0.41; the older ``rerun.dataframe`` API is gone).

    Args:
        path: the recording.
        entity: entity path, e.g. ``PID/pitch_deg``.
        component: column name, e.g. ``Scalars:scalars`` or ``Transform3D:translation``.
        timeline: ``iteration``, ``sim_time`` (seconds) or ``episode``.

    Returns:
        Columns ``<timeline>`` and ``values`` (a list per row: a multi-series entity has one
        value per series), sorted by the timeline (stable).
    """
    ent = entity if entity.startswith("/") else "/" + entity
    rows = []
    for chunk in RrdReader(str(path)).stream().filter(content=ent):
        if chunk.entity_path != ent:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if timeline not in names or component not in names:
            continue
        times = batch.column(names.index(timeline)).to_pylist()
        values = batch.column(names.index(component)).to_pylist()
        rows.extend((t, v) for t, v in zip(times, values, strict=True) if v is not None)
    out = pd.DataFrame(rows, columns=[timeline, "values"])
    if len(out) and hasattr(out[timeline].iloc[0], "total_seconds"):
        out[timeline] = [t.total_seconds() for t in out[timeline]]
    return out.sort_values(timeline, kind="stable").reset_index(drop=True)


def read_scalars(path: str | Path, entity: str, timeline: str = "iteration") -> pd.DataFrame:
    """A logged scalar series: :func:`read_component` plus ``value``, each row's first scalar."""
    out = read_component(path, entity, "Scalars:scalars", timeline)
    out["value"] = [v[0] if len(v) else math.nan for v in out["values"]]
    return out
