"""Rerun recordings: files the CLI verifies, and series that read back equal to what was logged."""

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
from replication.outputs import recording
from replication.world import model

RERUN = Path(sys.executable).parent / "rerun"
CAP = 60  # iterations per rollout: small recordings


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two PID episodes and one Q-table episode, plus two learning curves."""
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
        n_curves = rec.learning_curves(curves, moving_average=2)
    return {
        "path": path,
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


def test_blueprint_a_tab_per_policy_then_the_learning_curves(recorded):
    bp = recorded["rec"].blueprint()
    root = bp.root_container
    assert isinstance(root, rrb.Tabs)
    assert [t.name for t in root.contents] == [
        "PID",
        "Q_table",
        "learning curves (episode timeline)",
    ]
    pid, q_table, curves = root.contents
    # The 3D view shows that policy's robot, limits and floor only (no camera image, which
    # without a pinhole would put a warning on the view), the eye following the robot.
    (robot,) = [v for v in _views(pid) if isinstance(v, rrb.Spatial3DView)]
    assert robot.contents == ["+ /PID/robot/**", "+ /PID/limits/**", "+ /PID/floor"]
    eye = robot.properties["EyeControls3D"]
    # The eye tracks a view-sized box moving with the axle (tracking the chassis itself
    # puts Rerun's eye at 1.5 chassis radii: inside the robot).
    assert str(eye.tracking_entity.as_arrow_array()[0]) == "/PID/limits/view"
    corners = np.array(_static(recorded["path"], "/PID/limits/view", "positions", "Points3D"))
    assert np.ptp(corners, axis=0) == pytest.approx(2 * np.array(recording.VIEW_HALF_SIZES))
    # Frames were logged for the PID (camera_every=30): a 2D view of them.
    (camera,) = [v for v in _views(pid) if isinstance(v, rrb.Spatial2DView)]
    assert str(camera.origin) == "/PID/camera"
    plots = {v.name: v.contents for v in _views(pid) if isinstance(v, rrb.TimeSeriesView)}
    limit = env.true_pitch_limit(recorded["env"].scenario)
    assert plots[f"pitch (deg), ±{limit:.3g}° limit"] == [
        "+ $origin/pitch_deg",
        "+ $origin/pitch_limit_deg",
    ]
    assert "Q value per action" not in plots  # a PID has no Q values
    q_plots = [v.name for v in _views(q_table) if isinstance(v, rrb.TimeSeriesView)]
    assert "Q value per action" in q_plots
    assert [str(v.origin) for v in _views(curves)] == [
        "/learning/qlearning/gamma_0.999/learnable/alpha_0.7",
        "/learning/qlearning/gamma_0.999/learnable/alpha_0.8",
    ]


def test_two_level_names_make_a_tab_per_group(tmp_path):
    e = env.load("learnable", seed=0, max_iterations=5)
    with recording.Recording(tmp_path / "g.rrd") as rec:
        for name in ("learner A/paper", "learner A/gazebo", "learner B/paper"):
            rec.rollout(name, e, controllers.PID(), seed=0)
        bp = rec.blueprint()
    groups = bp.root_container.contents
    assert [g.name for g in groups] == ["learner_A", "learner_B"]
    assert [t.name for t in groups[0].contents] == ["paper", "gazebo"]
    assert len(recording.read_scalars(tmp_path / "g.rrd", "learner_A/gazebo/pitch_deg")) == 5
    assert (tmp_path / "g.rbl").is_file()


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
        assert (np.abs(p[:, :2] - centre[:2]) <= half[:2] - recording.FLOOR_MARGIN + 1e-6).all()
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
        recorded["path"],
        "learning/qlearning/gamma_0.999/learnable/alpha_0.7/seed_0/return",
        timeline="episode",
    )
    assert ret["value"].tolist() == [5.0, 7.0, 9.0, 60.0]
    ma = recording.read_scalars(
        recorded["path"],
        "learning/qlearning/gamma_0.999/learnable/alpha_0.7/seed_0/return_ma",
        timeline="episode",
    )
    assert ma["value"].tolist() == [5.0, 6.0, 8.0, 34.5]


def test_recording_does_not_change_the_rollout(recorded):
    from replication.rollout import rollout

    e = env.load("learnable", seed=0, max_iterations=CAP)
    plain = rollout(e, controllers.PID(), seed=1)
    pd.testing.assert_frame_equal(plain, recorded["pid"][1])
