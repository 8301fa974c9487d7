"""Rerun recordings: files the CLI verifies, series that read back equal to what was logged,
and layouts whose every view shows logged data on the timeline it opens on."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rerun.blueprint as rrb

from replication import controllers, env
from replication.agents import GreedyQTable, QLearningConfig
from replication.outputs import blueprint, recording, scene
from replication.world import model

RERUN = Path(sys.executable).parent / "rerun"
CAP = 60  # iterations per rollout: small recordings


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two PID episodes and one Q-table episode; two learning curves in a recording of their own."""
    path = tmp_path_factory.mktemp("rec") / "test.rrd"
    e = env.load("learnable", seed=0, max_iterations=CAP)
    q = np.random.default_rng(0).normal(size=(20, 10))
    qpolicy = GreedyQTable(QLearningConfig(), q)
    curves = pd.DataFrame(
        {
            "key": ["a"] * 4 + ["b"] * 4,
            "kind": "qlearning",
            "hidden": "",
            "gamma": 0.999,
            "scenario": "learnable",
            "overrides": "",
            "alpha": [0.7] * 4 + [0.8] * 4,
            "seed": 0,
            "episode": [0, 1, 2, 3] * 2,
            "return": [5.0, 7.0, 9.0, 60.0, 1.0, 2.0, 3.0, 4.0],
            "length": [6, 8, 10, 60, 2, 3, 4, 5],
            "epsilon": [1.0, 0.9, 0.8, 0.7] * 2,
        }
    )
    with recording.Recording(path, pose_every=5, camera_every=30, camera_size=(48, 64)) as rec:
        pid_tables = [rec.rollout("PID", e, controllers.PID(), seed=s) for s in (0, 1)]
        q_table = rec.rollout("Q table", e, qpolicy, seed=2)
    curves_path = path.with_name("curves.rrd")
    with recording.Recording(curves_path) as curves_rec:
        n_curves = curves_rec.learning_curves(curves, moving_average=2)
    return {
        "path": path,
        "curves": curves_path,
        "curves_rec": curves_rec,
        "pid": pid_tables,
        "q": q_table,
        "q_policy": qpolicy,
        "n_curves": n_curves,
        "rec": rec,
        "env": e,
    }


def test_rerun_cli_verifies_the_file_and_its_blueprint(recorded):
    rbl = recorded["path"].with_suffix(".rbl")
    assert rbl.is_file() and rbl == recorded["rec"].blueprint_path
    proc = subprocess.run(
        [str(RERUN), "rrd", "verify", str(recorded["path"]), str(rbl)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 files verified without error" in proc.stdout + proc.stderr


def test_blueprint_is_also_inside_the_recording(recorded):
    proc = subprocess.run(
        [str(RERUN), "rrd", "print", str(recorded["path"])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Blueprint" in proc.stdout  # a blueprint store beside the recording's own


def _static(path, entity, field, archetype="Boxes3D"):
    """The last static value of a component (of ``Boxes3D`` unless told)."""
    from rerun.chunk import RrdReader

    values = []
    for chunk in RrdReader(str(path)).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        name = f"{archetype}:{field}"
        if chunk.entity_path == entity and name in batch.schema.names:
            values += [v for v in batch.column(batch.schema.names.index(name)).to_pylist() if v]
    return values[-1]


def _views(item):
    """Every view under a blueprint container, depth first."""
    if isinstance(item, rrb.View):
        return [item]
    return [v for c in item.contents for v in _views(c)]


def test_blueprint_a_tab_per_policy_named_with_its_scenario(recorded):
    bp = recorded["rec"].blueprint()
    root = bp.root_container
    assert isinstance(root, rrb.Tabs)
    assert [t.name for t in root.contents] == ["PID · learnable", "Q table · learnable"]
    pid, q_table = root.contents
    # The 3D view shows that policy's robot, limits and floor only (no camera image, which
    # without a pinhole would put a warning on the view), the eye following the robot.
    (robot,) = [v for v in _views(pid) if isinstance(v, rrb.Spatial3DView)]
    assert robot.contents == ["+ /PID/robot/**", "+ /PID/limits/**", "+ /PID/floor"]
    eye = robot.properties["EyeControls3D"]
    # The eye tracks a view-sized box moving with the axle (tracking the chassis itself
    # puts Rerun's eye at 1.5 chassis radii: inside the robot).
    assert str(eye.tracking_entity.as_arrow_array()[0]) == "/PID/limits/view"
    corners = np.array(_static(recorded["path"], "/PID/limits/view", "positions", "Points3D"))
    assert np.ptp(corners, axis=0) == pytest.approx(2 * np.array(scene.VIEW_HALF_SIZES))
    # Frames were logged for the PID (camera_every=30): a 2D view of them.
    (camera,) = [v for v in _views(pid) if isinstance(v, rrb.Spatial2DView)]
    assert str(camera.origin) == "/PID/camera"
    plots = {v.name: v.contents for v in _views(pid) if isinstance(v, rrb.TimeSeriesView)}
    limit = env.true_pitch_limit(recorded["env"].scenario)
    assert plots[f"pitch (deg), ±{limit:.3g}° limit, ▼ episode start"] == [
        "+ /PID/pitch_deg",
        "+ /PID/pitch_limit_deg",
        "+ /PID/episode_start",
    ]
    assert "Q value per action" not in plots  # a PID has no Q values
    q_plots = [v.name for v in _views(q_table) if isinstance(v, rrb.TimeSeriesView)]
    assert "Q value per action" in q_plots


def _entities(path) -> dict[str, set[str]]:
    """Entity path -> the timelines its scalar rows are logged on."""
    from rerun.chunk import RrdReader

    out: dict[str, set[str]] = {}
    for chunk in RrdReader(str(path)).stream():
        names = chunk.to_record_batch().schema.names
        if "Scalars:scalars" in names:
            timelines = {n for n in names if n in ("iteration", "sim_time", "episode")}
            out.setdefault(chunk.entity_path, set()).update(timelines)
    return out


@pytest.mark.parametrize("which", ["path", "curves"])
def test_every_time_series_view_shows_scalars_on_the_timeline_it_opens_on(recorded, which):
    path = recorded[which]
    root, timeline = blueprint.read(path.with_suffix(".rbl"))
    assert timeline == ("sim_time" if which == "path" else "episode")
    logged = _entities(path)
    views = [v for v in root.views() if v.kind == "TimeSeries"]
    assert len(views) == (7 if which == "path" else 2)
    for view in views:
        shown = blueprint.shown(view, logged)
        assert shown, f"{view.name}: {view.query} shows nothing"
        assert all(timeline in logged[e] for e in shown), view.name


def test_a_filter_with_a_double_star_inside_the_path_shows_nothing(recorded):
    # The old learning-curve layout: Rerun 0.41 takes ``/**`` only at the end of a path.
    logged = _entities(recorded["curves"])
    origin = "/learning/qlearning/gamma_0.999/learnable/alpha_0.7"
    old = blueprint.Node("TimeSeries", origin=origin, query=["+ $origin/**/return_ma"])
    assert blueprint.shown(old, logged) == []
    subtree = blueprint.Node("TimeSeries", origin=origin, query=["+ $origin/**"])
    assert f"{origin}/seed_0/return_ma" in blueprint.shown(subtree, logged)
    minus = blueprint.Node(
        "TimeSeries", origin=origin, query=["+ $origin/**", "- $origin/seed_0/return"]
    )
    assert f"{origin}/seed_0/return" not in blueprint.shown(minus, logged)


def test_learning_curves_a_view_per_configuration_with_a_line_per_seed(recorded):
    root, _ = blueprint.read(recorded["curves"].with_suffix(".rbl"))
    assert root.kind == "grid"
    assert [v.name for v in root.views()] == [
        "Q-learning α 0.7 · learnable: return, moving average",
        "Q-learning α 0.8 · learnable: return, moving average",
    ]
    base = "/learning/qlearning/gamma_0.999/learnable"
    assert [v.query for v in root.views()] == [
        [f"+ {base}/alpha_0.7/seed_0/return_ma"],
        [f"+ {base}/alpha_0.8/seed_0/return_ma"],
    ]


def test_rollouts_and_curves_never_share_a_recording(tmp_path):
    e = env.load("learnable", seed=0, max_iterations=5)
    curves = pd.DataFrame({"key": "a", "kind": "qlearning", "alpha": 0.7, "seed": 0,
                           "episode": [0, 1], "return": [1.0, 2.0], "length": [1, 2],
                           "epsilon": [1.0, 0.9]})  # fmt: skip
    with pytest.raises(ValueError, match="write learning curves to a recording of their own"):
        with recording.Recording(tmp_path / "a.rrd") as rec:
            rec.rollout("PID", e, controllers.PID(), seed=0)
            rec.learning_curves(curves)
    assert not list(tmp_path.iterdir())  # the failed recording left nothing
    with pytest.raises(ValueError, match="write rollouts to a recording of their own"):
        with recording.Recording(tmp_path / "b.rrd") as rec:
            rec.learning_curves(curves)
            rec.rollout("PID", e, controllers.PID(), seed=0)
    assert not list(tmp_path.iterdir())


def _colors(path, entity, archetype="SeriesLines"):
    """The static colours of a series entity, as (r, g, b)."""
    packed = _static(path, entity, "colors", archetype)
    return [((c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255) for c in packed]


def test_no_two_series_of_one_plot_share_a_colour(recorded):
    path = recorded["path"]
    root, _ = blueprint.read(path.with_suffix(".rbl"))
    logged = list(_entities(path))
    for view in (v for v in root.views() if v.kind == "TimeSeries"):
        colours = []
        for ent in blueprint.shown(view, logged):
            kind = "SeriesPoints" if ent.endswith("episode_start") else "SeriesLines"
            got = _colors(path, ent, kind)
            if ent.endswith("pitch_limit_deg"):
                got = got[:1]  # +limit and -limit: one limit, one colour
            colours += got
        assert len(colours) == len(set(colours)), f"{view.name}: {colours}"
    assert _colors(path, "/PID/command_m_s") != _colors(path, "/PID/base_speed")
    q = _colors(path, "/Q_table/q_values")
    assert len(q) == 10 and q[0][2] > q[0][0] and q[-1][0] > q[-1][2]  # blue to red


def test_labels_as_a_reader_writes_them():
    assert recording.human("DQN 40x40 (alpha 0.7, gamma 0.9)") == "DQN 2×40 (α 0.7, γ 0.9)"
    assert recording.human("DQN 20x10, standard options") == "DQN 20×10, standard options"
    assert recording.with_scenario("PID", "gazebo") == "PID · gazebo"
    assert recording.with_scenario("gazebo, no velocity reset", "gazebo") == (
        "gazebo, no velocity reset"
    )
    dqn = {"kind": "dqn", "hidden": "40x40", "gamma": 0.9, "scenario": "gazebo", "alpha": 0.7}
    assert recording.config_label(dqn) == ("DQN 2×40 γ 0.9 α 0.7 · gazebo", "DQN 2×40 γ 0.9")
    q = {"kind": "qlearning", "hidden": "", "gamma": 0.999, "scenario": "gazebo", "alpha": 0.7}
    assert recording.config_label(q) == ("Q-learning α 0.7 · gazebo", "Q-learning")
    assert recording.config_label(q | {"gamma": 0.9})[0] == "Q-learning γ 0.9 α 0.7 · gazebo"


def test_two_level_names_make_a_tab_per_group(tmp_path):
    e = env.load("learnable", seed=0, max_iterations=5)
    with recording.Recording(tmp_path / "g.rrd") as rec:
        for name in ("learner A/paper", "learner A/gazebo", "learner B/learnable"):
            rec.rollout(name, e, controllers.PID(), seed=0)
        bp = rec.blueprint()
    groups = bp.root_container.contents
    assert [g.name for g in groups] == ["learner A", "learner B"]
    assert [t.name for t in groups[0].contents] == ["paper · learnable", "gazebo · learnable"]
    assert [t.name for t in groups[1].contents] == ["learnable"]
    assert len(recording.read_scalars(tmp_path / "g.rrd", "learner_A/gazebo/pitch_deg")) == 5
    assert (tmp_path / "g.rbl").is_file()


def test_episode_starts_are_marked_on_the_upper_limit(recorded):
    first, _ = recorded["pid"]
    limit = env.true_pitch_limit(recorded["env"].scenario)
    marks = recording.read_scalars(recorded["path"], "PID/episode_start")
    assert marks["iteration"].tolist() == [1, len(first) + 1]
    assert marks["value"].tolist() == pytest.approx([limit, limit])
    assert _static(recorded["path"], "/PID/episode_start", "markers", "SeriesPoints") == [7]


def test_pitch_limit_lines_at_each_episodes_ends(recorded):
    first, second = recorded["pid"]
    limit = env.true_pitch_limit(recorded["env"].scenario)
    back = recording.read_component(recorded["path"], "PID/pitch_limit_deg")
    n1 = len(first)
    assert back["iteration"].tolist() == [1, n1, n1 + 1, n1 + len(second)]
    np.testing.assert_allclose(np.array(back["values"].tolist()), [[limit, -limit]] * 4)


def test_limit_lines_ride_on_the_axle_and_the_floor_covers_the_path(recorded):
    path = recorded["path"]
    left, right, axle, chassis = (
        np.array(
            [v[0] for v in recording.read_component(path, ent, "Transform3D:translation")["values"]]
        )
        for ent in (
            "PID/robot/left_wheel",
            "PID/robot/right_wheel",
            "PID/limits",
            "PID/robot/chassis",
        )
    )
    np.testing.assert_allclose(axle, (left + right) / 2, atol=1e-6)  # stored as float32
    centre, half = (np.array(_static(path, "/PID/floor", c)[0]) for c in ("centers", "half_sizes"))
    for p in (chassis, left, right):
        assert (np.abs(p[:, :2] - centre[:2]) <= half[:2] - scene.FLOOR_MARGIN + 1e-6).all()
    assert centre[2] + half[2] <= 0.0  # the floor's top is at or below z = 0


def test_recording_is_small(recorded):
    assert recorded["path"].stat().st_size < 1_000_000


def test_pitch_reads_back_on_both_timelines(recorded):
    first, second = recorded["pid"]
    logged = pd.concat([first, second], ignore_index=True)
    back = recording.read_scalars(recorded["path"], "PID/pitch_deg", timeline="iteration")
    np.testing.assert_allclose(back["value"].to_numpy(), logged["pitch_true_deg"].to_numpy())
    # Episodes follow one another on the iteration timeline: the second starts after the first.
    expected_it = np.concatenate([first["iteration"], len(first) + second["iteration"]])
    assert back["iteration"].tolist() == expected_it.tolist()
    on_time = recording.read_scalars(recorded["path"], "PID/pitch_deg", timeline="sim_time")
    expected_t = np.concatenate([first["time_s"], first["time_s"].iloc[-1] + second["time_s"]])
    np.testing.assert_allclose(on_time["sim_time"].to_numpy(), expected_t, atol=1e-6)
    episode = recording.read_scalars(recorded["path"], "PID/episode")
    assert episode["value"].tolist() == [0.0] * len(first) + [1.0] * len(second)


def test_wheel_speeds_and_q_values_read_back(recorded):
    q_table = recorded["q"]
    wheels = recording.read_component(recorded["path"], "Q_table/wheel_speed")
    np.testing.assert_allclose(
        np.array(wheels["values"].tolist()),
        q_table[["wheel_speed_left", "wheel_speed_right"]].to_numpy(),
    )
    q = recording.read_component(recorded["path"], "Q_table/q_values")
    assert len(q) == len(q_table)
    np.testing.assert_allclose(np.array(q["values"].tolist()), np.stack(q_table["q_values"]))
    assert all(len(v) == 10 for v in q["values"])


def test_robot_poses_are_the_simulated_geom_poses(recorded):
    first, _ = recorded["pid"]
    pos = recording.read_component(recorded["path"], "PID/robot/chassis", "Transform3D:translation")
    its = pos["iteration"].tolist()
    # Every 5th iteration, plus the first and the last of each episode.
    assert its[:3] == [1, 5, 10]
    assert its.count(len(first)) == 1
    xyz = np.array([v[0] for v in pos["values"]])
    # The chassis centre rides above the axle: wheel radius + half the box height (the
    # robot stays near upright under PID), and the wheels stay on the floor.
    centre_height = model.WHEEL_RADIUS - model.LEFT_WHEEL_POS[2] + model.CHASSIS_ABOVE_FOOTPRINT
    np.testing.assert_allclose(xyz[:, 2], centre_height, atol=0.005)
    wheel = recording.read_component(
        recorded["path"], "PID/robot/left_wheel", "Transform3D:translation"
    )
    wz = np.array([v[0][2] for v in wheel["values"]])
    np.testing.assert_allclose(wz, model.WHEEL_RADIUS, atol=0.004)


def test_camera_frames_at_the_stated_rate(recorded):
    from rerun.chunk import RrdReader

    rows = 0
    for chunk in RrdReader(str(recorded["path"])).stream().filter(content="/PID/camera"):
        rows += chunk.num_rows
    n = sum(1 + len(t) // 30 for t in recorded["pid"])  # iteration 1, then every 30th
    assert rows == n


def test_learning_curves_read_back(recorded):
    assert recorded["n_curves"] == 2
    ret = recording.read_scalars(
        recorded["curves"],
        "learning/qlearning/gamma_0.999/learnable/alpha_0.7/seed_0/return",
        timeline="episode",
    )
    assert ret["value"].tolist() == [5.0, 7.0, 9.0, 60.0]
    ma = recording.read_scalars(
        recorded["curves"],
        "learning/qlearning/gamma_0.999/learnable/alpha_0.7/seed_0/return_ma",
        timeline="episode",
    )
    # the authors' leading window (measures.moving_average): episode e averages e and e + 1
    assert ma["value"].tolist() == [6.0, 8.0, 34.5]
    assert ma["episode"].tolist() == ret["episode"].tolist()[:3]


def test_recording_does_not_change_the_rollout(recorded):
    from replication.rollout import rollout

    e = env.load("learnable", seed=0, max_iterations=CAP)
    plain = rollout(e, controllers.PID(), seed=1)
    pd.testing.assert_frame_equal(plain, recorded["pid"][1])


def test_a_group_of_many_variants_gets_a_tab_per_base_scenario(tmp_path):
    e = env.load("gazebo", seed=0, max_iterations=3)
    variants = ["paper", "gazebo", *(f"gazebo, mechanism {k} undone" for k in range(8))]
    with recording.Recording(tmp_path / "v.rrd") as rec:
        for v in variants:
            rec.rollout(f"learner/{v}", e, controllers.PID(), seed=0)
        bp = rec.blueprint()
    (learner,) = bp.root_container.contents
    assert len(variants) > blueprint.TAB_MAX
    assert [t.name for t in learner.contents] == ["paper · gazebo", "gazebo"]
    assert [t.name for t in learner.contents[1].contents] == [
        "gazebo",
        *(f"mechanism {k} undone" for k in range(8)),
    ]


def test_a_recording_that_cannot_be_committed_leaves_no_layout_behind(tmp_path, monkeypatch):
    def full(self):
        raise OSError(28, "No space left on device", str(self.path))

    monkeypatch.setattr(recording.files.AtomicFile, "commit", full)
    e = env.load("learnable", seed=0, max_iterations=3)
    with pytest.raises(OSError, match="No space"):
        with recording.Recording(tmp_path / "full.rrd") as rec:
            rec.rollout("PID", e, controllers.PID(), seed=0)
    assert not list(tmp_path.iterdir())  # no temporary, and no .rbl without its .rrd


def _curve_tabs(n_scenarios: int) -> rrb.Container:
    panels = [
        blueprint.CurvePanel(f"{kind} α {a} · s{k}", kind, [f"learning/{kind}/{a}/s{k}/seed_0/r"])
        for kind in ("Q-learning", "DQN 2×40 γ 0.9")
        for k in range(n_scenarios)
        for a in (0.7, 0.8)
    ]
    return blueprint.learning_curves(panels).root_container


def test_many_learning_curves_go_in_a_tab_per_learner_then_pages_of_scenarios():
    root = _curve_tabs(3)  # 6 views per learner: a tab per learner, each one grid of 6
    assert isinstance(root, rrb.Tabs) and [t.name for t in root.contents] == [
        "Q-learning",
        "DQN 2×40 γ 0.9",
    ]
    assert all(isinstance(t, rrb.Grid) and len(t.contents) == 6 for t in root.contents)
    root = _curve_tabs(10)  # 20 views per learner: pages of three whole scenarios (6 views)
    q = root.contents[0]
    assert isinstance(q, rrb.Tabs)
    assert [t.name for t in q.contents] == ["s0 … s2", "s3 … s5", "s6 … s8", "s9"]
    assert [len(g.contents) for g in q.contents] == [6, 6, 6, 2]  # a scenario's alphas together


def test_greedy_episodes_follow_until_enough_iterations_are_logged(tmp_path, monkeypatch):
    """A policy that falls fast is logged over several episodes, so its plots draw lines:
    the first from the run's seed, the next ones the same session's next tilts."""
    from replication import rollout
    from replication.runs import spec as spec_mod
    from replication.runs import store, sweep
    from replication.world.scenarios import GAZEBO_MECHANISMS

    monkeypatch.setenv("REPLICATION_RESULTS", str(tmp_path))
    fast_fall = GAZEBO_MECHANISMS["no velocity reset"] | {"max_iterations": 200}
    spec = spec_mod.RunSpec.make("qlearning", "gazebo", 5, 1, fast_fall)
    sweep.run_sweep([spec], progress=False)
    with recording.Recording(tmp_path / "one.rrd") as rec:
        one = recording.greedy_rollouts(rec, [spec], min_iterations=1)
    with recording.Recording(tmp_path / "many.rrd") as rec:
        many = recording.greedy_rollouts(rec, [spec], min_iterations=40, max_episodes=6)
    assert one["episode"].unique().tolist() == [0]
    policy = store.load_policy(spec)
    e = env.load(spec.scenario, seed=1)
    expected = [rollout.rollout(e, policy, seed=1).drop(columns="q_values")]
    while sum(map(len, expected)) < 40 and len(expected) < 6:
        expected.append(rollout.rollout(e, policy).drop(columns="q_values"))
    assert len(expected) > 1  # this policy falls within 40 iterations: the case in point
    assert many["episode"].nunique() == len(expected)
    for k, table in enumerate(expected):
        got = many[many["episode"] == k][table.columns].reset_index(drop=True)
        pd.testing.assert_frame_equal(got, table, check_like=True)
    summary = recording.greedy_summary(many)
    assert summary["episodes logged"].tolist() == [len(expected)]
    assert summary["first episode: iterations held"].tolist() == [int(expected[0]["reward"].sum())]
    for field_name in ("min_iterations", "max_episodes"):
        with pytest.raises(ValueError, match=field_name):
            recording.greedy_rollouts(rec, [spec], **{field_name: 0})
