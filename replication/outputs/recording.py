"""Rerun recordings: greedy rollouts of trained agents and controllers, or learning curves.

A :class:`Recording` writes one ``.rrd`` file (``rr.RecordingStream(...).save(path)``, no
viewer needed; open it with ``make view RRD=path``) and its layout beside it as ``.rbl``
(:mod:`replication.outputs.blueprint`). It holds rollouts or learning curves, not both (a
tab of learning curves beside rollouts would stay empty: see the blueprint module).

**Rollouts** (:meth:`Recording.rollout`) are logged under one entity per policy,
``<policy>`` (:func:`entity_name` of its name; a name ``<group>/<policy>`` has two
levels, a tab of tabs in the viewer):

* the robot in 3D, its limit lines and its floor (:mod:`replication.outputs.scene`);
* ``<policy>/pitch_deg``, ``pitch_limit_deg`` (+-limit, true-pitch degrees, at each
  episode's first and last iteration), ``episode_start`` (a marker at +limit on each
  episode's first iteration), ``pitch_reading``, ``pitch_rate_deg_s``, ``command_m_s``,
  ``wheel_speed`` (left, right; rad/s), ``base_speed``, ``reward``, ``episode``, and
  ``q_values`` (one series per action) when the policy has them; each series with its own
  colour and legend name;
* ``<policy>/events`` -- a text log line at each episode's start and end;
* ``<policy>/camera`` -- optionally, a JPEG frame from MuJoCo's offscreen renderer every
  ``camera_every`` iterations.

Timelines ``iteration`` (sequence) and ``sim_time`` (duration, s) continue across a
policy's episodes, so consecutive episodes play back one after the other. Each tab is
named as a reader says it, with its scenario: ``DQN 2×40 (α 0.7, γ 0.9) · gazebo``.

**Learning curves** (:meth:`Recording.learning_curves`) go on an ``episode`` timeline
under ``learning/<configuration>/seed_<s>/{return,return_ma,length,epsilon}``, a view per
configuration named like ``Q-learning α 0.7 · gazebo``.

Scalars and poses are sent column-wise (``rr.send_columns``): a 2000-iteration rollout
costs tens of kilobytes.
"""

from __future__ import annotations

import errno
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from replication import env as env_mod
from replication import files
from replication.agents import QLearningConfig
from replication.outputs import blueprint, scene, series
from replication.rollout import rollout as run_rollout
from replication.runs import store


def entity_part(name: str) -> str:
    """A label as one entity-path part: letters, digits, ``_ . -`` (others become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", str(name)).strip("_") or "_"


def entity_name(name: str) -> str:
    """A policy name as an entity path: each ``/``-separated level one :func:`entity_part`."""
    return "/".join(entity_part(p) for p in str(name).split("/") if p.strip()) or "_"


def _empty(v: Any) -> bool:
    return v in ("", None) or (isinstance(v, float) and math.isnan(v))


def _part(column: str, value: Any) -> str:
    """A configuration value as an entity-path part: ``alpha_0.7`` (floats), else the value."""
    return entity_part(f"{column}_{value:g}" if isinstance(value, float) else f"{value}")


def network_text(hidden: Any) -> str:
    """Hidden widths as a reader writes them: ``(40, 40)`` or ``40x40`` -> ``2×40``."""
    widths = [int(w) for w in re.findall(r"\d+", str(hidden))]
    if not widths:
        return ""
    if len(set(widths)) == 1:
        return f"{len(widths)}×{widths[0]}"
    return "×".join(map(str, widths))


def human(name: str) -> str:
    """A policy or learner name as a reader writes it: ``DQN 40x40 (alpha 0.7, gamma 0.9)``
    -> ``DQN 2×40 (α 0.7, γ 0.9)``."""
    text = re.sub(r"\b\d+(?:x\d+)+\b", lambda m: network_text(m.group(0)), str(name))
    return re.sub(r"\bgamma\b", "γ", re.sub(r"\balpha\b", "α", text))


def with_scenario(label: str, scenario: str) -> str:
    """``label · scenario``, unless the label already names the scenario."""
    return label if not scenario or scenario in label else f"{label} · {scenario}"


_QLEARNING_GAMMA = QLearningConfig().gamma


def config_label(values: Mapping[str, Any]) -> tuple[str, str]:
    """A run configuration's name and its section (the learner), from table columns such as
    ``kind``, ``hidden``, ``gamma``, ``alpha``, ``scenario``, ``overrides``, ``learner``,
    ``variant``: e.g. ``("DQN 2×40 γ 0.9 α 0.7 · gazebo", "DQN 2×40 γ 0.9")``."""
    head, tail = [], []
    kinds = {"qlearning": "Q-learning", "dqn": "DQN"}
    for c, v in values.items():
        if _empty(v):
            continue
        if c == "kind":
            head.append(kinds.get(str(v), str(v)))
        elif c == "hidden":
            head.append(network_text(v))
        elif c == "gamma" and values.get("kind") == "qlearning" and v == _QLEARNING_GAMMA:
            continue  # the paper's, in every Q-learning run of it
        elif c in ("gamma", "alpha"):
            head.append(f"{'γ' if c == 'gamma' else 'α'} {v:g}")
        elif c in ("learner",):
            head.append(human(v))
        else:  # scenario, overrides, variant, ...
            tail.append(str(v))
    section = " ".join(p for p in head if not p.startswith("α")) or (head[0] if head else "")
    return " · ".join([" ".join(head), *tail]).strip(" ·"), section


def spec_label(spec) -> str:
    """A run's configuration as a reader writes it: ``DQN 2×40 γ 0.9 α 0.7``."""
    values = {"kind": spec.kind, "hidden": spec.agent.hidden if spec.kind == "dqn" else ""}
    return config_label(values | {"gamma": spec.agent.gamma, "alpha": spec.agent.alpha})[0]


def _log_capture(
    rec: rr.RecordingStream,
    panel: blueprint.PolicyPanel,
    table: pd.DataFrame,
    it0: int,
    t0: float,
    poses: Sequence[scene.Pose],
    frames: Sequence[tuple[int, np.ndarray]],
    bounds: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Logs an episode's captured poses (and the floor under them) and camera frames; the
    floor's new bounds."""
    ent = panel.entity
    if poses:
        p_it = np.array([p[0] for p in poses], dtype=np.int64)
        p_t = t0 + table.set_index("iteration").loc[p_it, "time_s"].to_numpy(dtype=np.float64)
        scene.log_poses(rec, ent, poses, series.index(it0 + p_it, p_t))
        if bounds is None:
            panel.start = tuple(float(x) for x in poses[0][1][0])
        bounds = scene.floor_bounds(poses, bounds)
        scene.log_floor(rec, ent, bounds)
    for i, img in frames:
        rec.set_time("iteration", sequence=int(it0 + i))
        rec.set_time("sim_time", duration=float(t0 + table["time_s"].iloc[i - 1]))
        rec.log(f"{ent}/camera", rr.Image(img).compress(jpeg_quality=70))
        panel.camera = True
    return bounds


def _finish(rec: rr.RecordingStream, file: files.AtomicFile, path: Path, commit: bool) -> None:
    """Flushes and closes the sink, then renames the recording onto ``path`` or removes it."""
    try:
        rec.flush()
        rec.disconnect()
    except RuntimeError as err:  # rerun's file writer failed (a full disk...)
        file.discard()
        raise OSError(errno.EIO, f"the recording could not be written ({err})", str(path)) from err
    except BaseException:
        file.discard()
        raise
    try:
        if commit:
            file.commit()
    finally:
        file.discard()  # no temporary left (after a commit: nothing to do)


class Recording:
    """One ``.rrd`` file of rollouts or of learning curves (a context manager)."""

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
        if pose_every < 1 or camera_every < 0:
            raise ValueError("pose_every must be >= 1 and camera_every >= 0")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.blueprint_path = self.path.with_suffix(".rbl")  #: the layout beside it, ``.rbl``
        #: What :class:`replication.outputs.scene.Capture` keeps of each rollout.
        self.capture = {"pose_every": int(pose_every), "camera_every": int(camera_every)}
        self.capture |= {"camera_size": camera_size, "camera": camera}
        self.application_id = application_id
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id or self.path.stem)
        self._file = files.AtomicFile(self.path)  # renamed onto path when closed complete
        self.rec.save(str(self._file.tmp))
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        #: What each policy's tab shows, by entity path.
        self.panels: dict[str, blueprint.PolicyPanel] = {}
        #: What each learning-curve view shows, by configuration entity path.
        self.curves: dict[str, blueprint.CurvePanel] = {}
        self._cursor: dict[str, tuple[int, float, int]] = {}  # entity -> iteration, time, episodes
        self._bounds: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # entity -> floor's (x, y) box
        self._closed = False

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(complete=exc_type is None)

    def blueprint(self) -> rrb.Blueprint:
        """The viewer's layout for what was logged (:mod:`replication.outputs.blueprint`)."""
        if self.curves:
            return blueprint.learning_curves(list(self.curves.values()))
        return blueprint.rollouts(list(self.panels.values()))

    def close(self, complete: bool = True) -> None:
        """Flushes and closes the file: if ``complete``, sends :meth:`blueprint` into it,
        renames the recording onto :attr:`path`, then saves the layout beside it as
        :attr:`blueprint_path`; else removes it (an interrupted recording never sits under
        the final name, and leaves no ``.rbl`` without its ``.rrd``).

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
            _finish(self.rec, self._file, self.path, commit=False)
            raise
        _finish(self.rec, self._file, self.path, commit=complete)
        if bp is not None:
            blueprint.save(bp, self.application_id, self.blueprint_path)

    def _holds(self, kind: str) -> None:
        if self.curves if kind == "rollouts" else self.panels:
            held = "learning curves" if self.curves else "rollouts"
            raise ValueError(
                f"{self.path.name} holds {held}: write {kind} to a recording of their own "
                "(rollouts play on sim_time, curves lie on episode; a plot shows one timeline)"
            )

    # --- rollouts -----------------------------------------------------------------------
    def rollout(
        self,
        entity: str,
        e,
        policy,
        seed: int | None = None,
        iterations: int | None = None,
        label: str | None = None,
    ) -> pd.DataFrame:
        """Runs one episode of ``policy`` in ``e`` (``replication.rollout.rollout``) and logs it.

        Returns:
            The rollout table (the same as an unrecorded rollout: recording only reads).
        """
        self._holds("rollouts")
        capture = scene.Capture(e, **self.capture)
        table = run_rollout(e, policy, iterations=iterations, seed=seed, on_step=capture)
        actions = getattr(getattr(policy, "cfg", None), "actions", None)
        self.log_rollout(
            entity, table, e, capture.poses, capture.frames, seed=seed, actions=actions, label=label
        )
        return table

    def _open_policy(self, entity: str, e, table: pd.DataFrame, actions, label) -> str:
        """The policy's entity path; on its first episode, logs its statics and its panel."""
        ent = entity_name(entity)
        if ent in self.panels:
            return ent
        limit = env_mod.true_pitch_limit(e.scenario)
        scene.log_robot(self.rec, ent, e, limit)
        series.log_styles(self.rec, ent, limit, actions if "q_values" in table.columns else None)
        levels = [p.strip() for p in str(entity).split("/") if p.strip()]
        self.panels[ent] = blueprint.PolicyPanel(
            entity=ent,
            label=label or with_scenario(human(levels[-1]), e.scenario.name.split("+")[0]),
            limit=limit,
            group=human(levels[0]) if len(levels) > 1 else "",
        )
        self._cursor[ent] = (0, 0.0, 0)
        return ent

    def log_rollout(
        self,
        entity: str,
        table: pd.DataFrame,
        e,
        poses: Sequence[scene.Pose] = (),
        frames: Sequence[tuple[int, np.ndarray]] = (),
        seed: int | None = None,
        actions: Sequence[float] | None = None,
        label: str | None = None,
    ) -> None:
        """Logs a rollout table (and captured poses and frames) as the entity's next episode.

        ``label`` names the policy's tab (default: its name as a reader writes it, with
        the scenario of ``e``); the first episode's label stays.
        """
        self._holds("rollouts")
        ent = self._open_policy(entity, e, table, actions, label)
        panel = self.panels[ent]
        it0, t0, episode = self._cursor[ent]
        if len(table) == 0:
            return
        it = it0 + table["iteration"].to_numpy(dtype=np.int64)
        t = t0 + table["time_s"].to_numpy(dtype=np.float64)
        series.log_rollout_series(self.rec, ent, table, it, t, episode, panel.limit)
        panel.q_values = panel.q_values or "q_values" in table.columns
        if poses or frames:
            self._bounds[ent] = _log_capture(
                self.rec, panel, table, it0, t0, poses, frames, self._bounds.get(ent)
            )
        series.log_events(self.rec, ent, table, it0, t0, episode, seed)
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
                many episodes, and show it instead of the return (0: off).

        Returns:
            The number of runs logged.
        """
        self._holds("learning curves")
        cols = [c for c in group if c in table.columns]
        by = ["key", "variant"] if "variant" in table else ["key"]  # one run, two labels
        runs = list(table.groupby(by, sort=False))
        for _key, run in runs:
            values = {c: run[c].iloc[0] for c in cols}
            path = "/".join([root, *(_part(c, v) for c, v in values.items() if not _empty(v))])
            seed = int(run["seed"].iloc[0])
            panel = self.curves.setdefault(path, blueprint.CurvePanel(*config_label(values)))
            panel.moving_average = panel.moving_average and bool(moving_average)
            leaf = "return_ma" if moving_average else "return"
            panel.series.append(f"{path}/seed_{seed}/{leaf}")
            series.log_curve(self.rec, f"{path}/seed_{seed}", run, seed, moving_average)
        return len(runs)


#: Greedy episodes are logged until this many iterations (or :data:`MAX_GREEDY_EPISODES`):
#: a policy that falls within an iteration or two still draws lines, not a point.
MIN_GREEDY_ITERATIONS = 50
MAX_GREEDY_EPISODES = 20


def greedy_rollouts(
    recording: Recording,
    specs: Sequence,
    entity: str | None = None,
    runs_root: str | Path | None = None,
    names: Sequence[str] | None = None,
    min_iterations: int = MIN_GREEDY_ITERATIONS,
    max_episodes: int = MAX_GREEDY_EPISODES,
) -> pd.DataFrame:
    """Rolls out and logs the greedy policy of each trained run, on its own scenario and seed.

    The first episode starts from the run's seed (``env.load(scenario, seed=seed)``'s first
    tilt); while fewer than ``min_iterations`` are logged, further episodes follow in the
    same session (the next tilts it draws), up to ``max_episodes``, each marked as an
    episode of its own in the recording.

    Args:
        recording: where to log.
        specs: :class:`replication.runs.spec.RunSpec` of finished runs.
        entity: entity name; default per run configuration (kind, hidden, gamma, alpha).
        runs_root: the runs directory (default ``results/runs``).
        names: one entity name per spec (overrides ``entity``), e.g. ``learner/variant``.
        min_iterations: log episodes until at least this many iterations (>= 1).
        max_episodes: but no more than this many episodes per run (>= 1).

    Returns:
        The rollout tables stacked with ``key``, ``policy``, ``seed`` and ``episode``
        (0 for the first) columns.
    """
    if names is not None and len(names) != len(specs):
        raise ValueError(f"{len(names)} names for {len(specs)} runs")
    for field_name, value in (("min_iterations", min_iterations), ("max_episodes", max_episodes)):
        if int(value) < 1:
            raise ValueError(f"{field_name} must be >= 1, got {value!r}")
    frames = []
    for k, spec in enumerate(specs):
        policy = store.load_policy(spec, runs_root)
        e = env_mod.load(spec.scenario, seed=int(spec.seed))
        cfg = spec.agent
        name = (names[k] if names is not None else None) or entity
        label = None
        if name is None:
            net = f"_{cfg.hidden_label}_g{cfg.gamma:g}" if spec.kind == "dqn" else ""
            name = f"{spec.kind}{net}_alpha_{cfg.alpha:g}"
            label = with_scenario(spec_label(spec), spec.scenario_name)
        logged = 0
        for episode in range(int(max_episodes)):
            seed = int(spec.seed) if episode == 0 else None  # then the session's next tilts
            t = recording.rollout(name, e, policy, seed=seed, label=label)
            t = t.drop(columns=["q_values"], errors="ignore")
            t.insert(0, "episode", episode)
            t.insert(0, "seed", int(spec.seed))
            t.insert(0, "policy", name)
            t.insert(0, "key", spec.key)
            frames.append(t)
            logged += len(t)
            if logged >= min_iterations:
                break
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def greedy_summary(greedy: pd.DataFrame) -> pd.DataFrame:
    """Per policy and seed, from :func:`greedy_rollouts`' table: the iterations held in the
    first greedy episode, the episodes logged, and the mean iterations held per episode."""
    held = greedy.groupby(["policy", "seed", "episode"], sort=False)["reward"].sum()
    by = held.groupby(level=["policy", "seed"], sort=False)
    return pd.DataFrame(
        {
            "first episode: iterations held": by.first().astype(int),
            "episodes logged": by.size(),
            "mean iterations held": by.mean().round(1),
        }
    )


def read_component(
    path: str | Path, entity: str, component: str = "Scalars:scalars", timeline: str = "iteration"
) -> pd.DataFrame:
    """Reads one logged component of one entity back from an ``.rrd``.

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
