"""Rerun recordings: greedy rollouts of trained agents and controllers, and learning curves.

A :class:`Recording` writes one ``.rrd`` file (``rr.RecordingStream(...).save(path)``, no
viewer needed; open it with ``make view RRD=path``). Every rollout is logged under one
entity per policy:

* ``<policy>/robot/{chassis,left_wheel,right_wheel}`` -- the robot in 3D: a box and two
  cylinders of the MJCF's sizes, posed every ``pose_every`` iterations from the simulated
  geom poses (each policy's robot is placed in its own lane, 0.4 m apart along y);
* ``<policy>/pitch_deg``, ``pitch_reading``, ``pitch_rate_deg_s``, ``command_m_s``,
  ``wheel_speed`` (left, right; rad/s), ``base_speed``, ``reward``, ``episode``, and
  ``q_values`` (one series per action) when the policy has them;
* ``<policy>/events`` -- a text log line at each episode's start and end;
* ``<policy>/camera`` -- optionally, a JPEG frame from MuJoCo's offscreen renderer every
  ``camera_every`` iterations.

Timelines: ``iteration`` (sequence) and ``sim_time`` (duration, s), both continuing
across a policy's episodes, so consecutive episodes play back one after the other.
Learning curves (:meth:`Recording.learning_curves`) go on an ``episode`` timeline under
``learning/<configuration>/seed_<s>/``.

Scalars and poses are sent column-wise (``rr.send_columns``): a 2000-iteration rollout
costs tens of kilobytes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pandas as pd
import rerun as rr
from rerun.chunk import RrdReader

from replication import env as env_mod
from replication import files
from replication.rollout import rollout as run_rollout
from replication.runs import store

#: Geoms drawn in 3D, by MJCF name.
ROBOT_GEOMS = ("chassis", "left_wheel", "right_wheel")
#: Lateral spacing of the policies' robots in the 3D view, m.
LANE_SPACING = 0.4
_COLORS = {"chassis": (51, 115, 204), "left_wheel": (31, 31, 31), "right_wheel": (31, 31, 31)}
_SCALARS = (
    ("pitch_deg", "pitch_true_deg"),
    ("pitch_reading", "pitch_reading"),
    ("pitch_rate_deg_s", "pitch_rate_deg_s"),
    ("command_m_s", "command_m_s"),
    ("base_speed", "base_speed"),
    ("reward", "reward"),
)


def entity_part(name: str) -> str:
    """A label as one entity-path part: letters, digits, ``_ . -`` (others become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", str(name)).strip("_") or "_"


def _quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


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
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log(
            "floor",
            rr.Boxes3D(
                half_sizes=[[1.0, 2.0, 0.001]],
                centers=[[0.0, 0.0, -0.001]],
                colors=[(200, 200, 200)],
            ),
            static=True,
        )
        self._cursor: dict[
            str, tuple[int, float, int]
        ] = {}  # entity -> (iteration, time, episodes)
        self._lanes: dict[str, int] = {}
        self._closed = False

    # --- context manager ----------------------------------------------------------------
    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(complete=exc_type is None)

    def close(self, complete: bool = True) -> None:
        """Flushes and closes the file: renamed onto :attr:`path` if ``complete``, else
        removed (an interrupted recording never sits under the final name)."""
        if not self._closed:
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()
            if complete:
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
        lane = self._lanes.setdefault(ent, len(self._lanes))
        self.rec.log(
            f"{ent}/robot", rr.Transform3D(translation=[0.0, lane * LANE_SPACING, 0.0]), static=True
        )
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
        ent = entity_part(entity)
        if ent not in self._cursor:
            self._static_robot(ent, e)
            if "q_values" in table.columns and actions is not None:
                names = [f"v={a:g}" for a in actions]
                self.rec.log(f"{ent}/q_values", rr.SeriesLines(names=names), static=True)
            self._cursor[ent] = (0, 0.0, 0)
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
        if "q_values" in table.columns:
            q = np.stack([np.asarray(v, dtype=np.float64) for v in table["q_values"]])
            self.rec.send_columns(
                f"{ent}/q_values", indexes=idx, columns=rr.Scalars.columns(scalars=q)
            )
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
        for i, img in frames:
            self.rec.set_time("iteration", sequence=int(it0 + i))
            self.rec.set_time("sim_time", duration=float(t0 + table["time_s"].iloc[i - 1]))
            self.rec.log(f"{ent}/camera", rr.Image(img).compress(jpeg_quality=70))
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
            base = "/".join([root, *parts, f"seed_{int(first['seed'])}"])
            idx = [rr.TimeColumn("episode", sequence=run["episode"].to_numpy(dtype=np.int64))]
            ret = run["return"].to_numpy(dtype=np.float64)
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


def greedy_rollouts(
    recording: Recording,
    specs: Sequence,
    entity: str | None = None,
    runs_root: str | Path | None = None,
) -> pd.DataFrame:
    """Rolls out and logs the greedy policy of each trained run, on its own scenario and seed.

    Args:
        recording: where to log.
        specs: :class:`replication.runs.spec.RunSpec` of finished runs.
        entity: entity name; default per run configuration (kind, hidden, alpha).
        runs_root: the runs directory (default ``results/runs``).

    Returns:
        The rollout tables stacked with ``key``, ``policy`` and ``seed`` columns.
    """
    frames = []
    for spec in specs:
        policy = store.load_policy(spec, runs_root)
        e = env_mod.load(spec.scenario, seed=int(spec.seed))
        cfg = spec.agent
        name = entity or (
            f"{spec.kind}"
            + (f"_{cfg.hidden_label}_g{cfg.gamma:g}" if spec.kind == "dqn" else "")
            + f"_alpha_{cfg.alpha:g}"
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
