"""Runs: keys, validation before anything runs, atomic resumable caching, Dask = local."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from replication import env, files, parameters, rollout, train
from replication.runs import executors, store, sweep
from replication.runs.spec import EPISODE_COLUMNS, RunSpec, grid
from replication.validation import ParameterError, SweepError

# Tiny runs: 5 episodes of at most 50 iterations (milliseconds each for Q-learning).
TINY = {"scenario": "learnable", "episodes": 5, "iterations": 50}


def _specs(alphas=(0.7, 0.8), seeds=(0, 1)) -> list[RunSpec]:
    return grid("qlearning", seeds=list(seeds), vary={"alpha": list(alphas)}, gamma=0.999, **TINY)


def _comparable(table: pd.DataFrame) -> pd.DataFrame:
    """Everything but the wall-clock column, in a canonical order."""
    t = table.drop(columns=["wall_time_s"]).sort_values(["key", "episode"]).reset_index(drop=True)
    return t


def _dirs(root):
    """The run directories (the store's own dot-directories -- locks -- left out)."""
    return sorted(p.name for p in root.iterdir() if p.name not in _OWN) if root.exists() else []


def _temps(root):
    return [p.name for p in root.rglob("*") if files.parse_temp(p.name)] if root.exists() else []


_OWN = (store.LOCKS, store.QUARANTINE)


# --- keys --------------------------------------------------------------------------------
def test_key_hashes_the_resolved_config():
    a = RunSpec.make("qlearning", "learnable", 10, 0, alpha=0.8)
    # alpha 0.8 is QLearningConfig's default: naming it or not is the same run.
    assert RunSpec.make("qlearning", "learnable", 10, 0).key == a.key
    assert RunSpec.make("qlearning", "learnable", 10, 0, alpha=0.7).key != a.key
    assert RunSpec.make("qlearning", "learnable", 10, 1, alpha=0.8).key != a.key
    assert RunSpec.make("qlearning", "learnable", 11, 0, alpha=0.8).key != a.key
    assert (
        RunSpec.make("qlearning", "learnable", 10, 0, {"max_iterations": 99}, alpha=0.8).key
        != a.key
    )
    assert len(a.key) == 12 and all(c in "0123456789abcdef" for c in a.key)
    # Round trip through the plain-data form (what workers receive).
    assert RunSpec.from_dict(json.loads(json.dumps(a.to_dict()))) == a


def test_grid_is_the_product_of_vary_and_seeds():
    specs = grid("dqn", seeds=[3, 4], vary={"alpha": [0.65, 0.7, 0.8]}, hidden=(20, 20), **TINY)
    assert len(specs) == 6
    assert [s.seed for s in specs] == [3, 4] * 3
    assert {s.agent_fields["alpha"] for s in specs} == {0.65, 0.7, 0.8}
    assert all(s.agent_fields["hidden"] == (20, 20) for s in specs)
    assert all(s.scenario.max_iterations == 50 for s in specs)
    assert len({s.key for s in specs}) == 6
    # Resolved once: the seeds of one combination share its config and scenario objects.
    assert specs[0].agent is specs[1].agent and specs[0].scenario is specs[5].scenario


# --- validation before anything runs -----------------------------------------------------
@pytest.mark.parametrize(
    "make, needle",
    [
        (
            lambda: grid("qlearning", scenario="nope", seeds=[0], episodes=5),
            "unknown scenario 'nope'",
        ),
        (lambda: grid("qlearning", seeds=[0], episodes=5, alpha=1.5), "'alpha' is 1.5"),
        (lambda: grid("qlearning", seeds=[], episodes=5), "argument 'seeds' is []"),
        (lambda: grid("qlearning", seeds=[0], episodes=0), "'episodes' is 0"),
        (lambda: grid("qlearning", seeds=[-1], episodes=5), "'seeds' is [-1]"),
        (lambda: grid("qlearning", seeds=[True], episodes=5), "'seeds' is [True]"),
        (lambda: grid("qlearning", seeds=[0], episodes=5, iterations=0), "'iterations' is 0"),
        (
            lambda: grid("qlearning", seeds=[0], episodes=5, vary={"alpha": []}),
            "varied field 'alpha'",
        ),
        (lambda: grid("sarsa", seeds=[0], episodes=5), "'kind' is 'sarsa'"),
        (
            lambda: grid("qlearning", seeds=[0], episodes=5, overrides={"torque": 1}),
            "'torque'",
        ),
        (lambda: RunSpec.make("qlearning", "learnable", 5, -1), "'seed' is -1"),
        (lambda: RunSpec.make("qlearning", "learnable", True, 0), "'episodes' is True"),
    ],
)
def test_bad_specs_fail_with_a_clear_error(make, needle):
    with pytest.raises(SweepError) as err:
        make()
    assert needle in str(err.value)


def test_a_bad_spec_cannot_be_made_and_run_sweep_checks_its_list_first(tmp_path):
    with pytest.raises(SweepError, match="'alpha' is 2.0"):  # resolved, so checked, when made
        RunSpec.make("qlearning", "learnable", 5, 0, alpha=2.0)
    good = RunSpec.make("qlearning", "learnable", 5, 0, {"max_iterations": 50})
    with pytest.raises(SweepError, match="not a RunSpec"):
        sweep.run_sweep([good, good.to_dict()], root=tmp_path / "runs", progress=False)
    assert not (tmp_path / "runs").exists()  # nothing was created, let alone trained
    with pytest.raises(SweepError, match="no runs"):
        sweep.run_sweep([], root=tmp_path / "runs", progress=False)


@pytest.mark.parametrize(
    "params, needle",
    [
        ({"alphas": [0.7, 1.5]}, "parameter 'alphas' is [0.7, 1.5]"),
        ({"alpha": 0.0}, "parameter 'alpha' is 0.0"),
        ({"seeds": []}, "parameter 'seeds' is []"),
        ({"seeds": [0, 0]}, "distinct"),
        ({"scenario": "no-such"}, "parameter 'scenario' is 'no-such'"),
        ({"compared_scenarios": ["paper", "x"]}, "bad: 'x'"),
        ({"episodes": 0}, "parameter 'episodes' is 0"),
        ({"run1_hidden": [20, 0]}, "parameter 'run1_hidden'"),
        ({"run2_gamma": 1.2}, "parameter 'run2_gamma' is 1.2"),
        ({"include_dqn": 1}, "True or False"),
        ({"episodes": True}, "parameter 'episodes' is True"),
        ({"frobnicate": 1}, "no check is defined for parameter 'frobnicate'"),
    ],
)
def test_check_parameters_names_the_bad_parameter(params, needle):
    with pytest.raises(ParameterError) as err:
        parameters.check(**params)
    assert needle in str(err.value)


def test_check_parameters_accepts_the_notebook_defaults():
    ok = {
        "scenario": "learnable",
        "seeds": [0, 1],
        "episodes": 1500,
        "iterations": 2000,
        "alphas": [0.7, 0.65, 0.8],
        "gamma": 0.999,
        "run1_hidden": [20, 20],
        "moving_average": 0,
        "compared_scenarios": [],
        "ablation_bases": ["gazebo", "learnable"],
        "camera_every": 0,
    }
    assert parameters.check(**ok) == ok


# --- caching, resume, atomicity ------------------------------------------------------------
def test_rerun_computes_only_missing_or_changed_runs(tmp_path):
    root = tmp_path / "runs"
    first = sweep.run_sweep(
        _specs(alphas=(0.7, 0.8), seeds=(0,)), root=root, workers=1, progress=False
    )
    assert len(first.attrs["sweep"]["computed"]) == 2
    mtimes = {
        k: (root / k / "meta.json").stat().st_mtime_ns for k in first.attrs["sweep"]["computed"]
    }
    # Change one parameter value: only the new runs are trained, the shared one is cached.
    second = sweep.run_sweep(
        _specs(alphas=(0.7, 0.65), seeds=(0,)), root=root, workers=1, progress=False
    )
    key_07 = _specs(alphas=(0.7,), seeds=(0,))[0].key
    assert second.attrs["sweep"]["cached"] == [key_07]
    assert len(second.attrs["sweep"]["computed"]) == 1
    assert (root / key_07 / "meta.json").stat().st_mtime_ns == mtimes[key_07]
    # The tidy table carries the config columns.
    assert {"key", "kind", "scenario", "seed", "alpha", "gamma", "hidden", "max_iterations"} <= set(
        second.columns
    )
    assert sorted(second["alpha"].unique()) == [0.65, 0.7]
    assert (second["max_iterations"] == 50).all()
    assert (second.groupby("key")["episode"].count() == 5).all()


_CRASH_SCRIPT = textwrap.dedent(
    """
    import os, sys
    from replication.runs import spec, sweep
    specs = spec.grid("qlearning", scenario="learnable", seeds=[0, 1], episodes=5, iterations=50,
                       vary={"alpha": [0.7, 0.8]}, gamma=0.999)
    done = []
    def crash(spec, path):
        done.append(spec.key)
        if len(done) == int(sys.argv[2]):
            os._exit(3)   # as abrupt as a kill: no cleanup, no atexit
    sweep.run_sweep(specs, root=sys.argv[1], workers=1, progress=False, on_result=crash)
    """
)


def test_interrupted_sweep_resumes_without_recomputing(tmp_path):
    root = tmp_path / "runs"
    proc = subprocess.run(
        [sys.executable, "-c", _CRASH_SCRIPT, str(root), "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 3, proc.stderr
    finished = _dirs(root)
    assert len(finished) == 2  # two complete runs, nothing half-written
    assert all(store.is_complete(root / k) for k in finished)
    assert not _temps(root)
    mtimes = {k: (root / k / "meta.json").stat().st_mtime_ns for k in finished}

    resumed = sweep.run_sweep(_specs(), root=root, workers=1, progress=False)
    assert sorted(resumed.attrs["sweep"]["cached"]) == finished
    assert len(resumed.attrs["sweep"]["computed"]) == 2
    assert {k: (root / k / "meta.json").stat().st_mtime_ns for k in finished} == mtimes

    fresh = sweep.run_sweep(_specs(), root=tmp_path / "fresh", workers=1, progress=False)
    pd.testing.assert_frame_equal(_comparable(resumed), _comparable(fresh))


def test_a_failed_write_leaves_no_directory(tmp_path, monkeypatch):
    root = tmp_path / "runs"
    spec = _specs(alphas=(0.7,), seeds=(0,))[0]

    def half_write(directory, spec, payload):
        (directory / "spec.json").write_text("{}")
        raise OSError("disk full")

    monkeypatch.setattr(store, "_write_files", half_write)
    with pytest.raises(OSError, match="disk full"):
        sweep.run_sweep([spec], root=root, workers=1, progress=False)
    assert _dirs(root) == []  # neither the run nor its temporary directory


def test_clean_stale_removes_only_the_projects_dead_temporaries(tmp_path):
    root = tmp_path / "runs"
    root.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    ours = files.temp_name("0123456789ab")
    stale = root / ours.replace(f".{os.getpid()}.", f".{dead.pid}.", 1)
    stale.mkdir()
    (stale / "episodes.parquet").write_bytes(b"half")
    stale_file = root / files.temp_name("x.png").replace(f".{os.getpid()}.", f".{dead.pid}.", 1)
    stale_file.write_bytes(b"half")
    live = root / ours  # this process's: kept
    live.mkdir()
    # What a user keeps there is not the project's: never touched (issue 8: clean_stale
    # used to remove any 12-hex directory without meta.json and any .tmp-* directory).
    (root / "deadbeef0123").mkdir()
    (root / "deadbeef0123" / "thesis.tex").write_text("chapter 1")
    (root / ".tmp-foo").mkdir()
    (root / ".tmp-foo" / "notes").write_text("mine")
    (root / f".tmp-0123456789ab-{socket.gethostname()}-{dead.pid}-abcd1234").mkdir()
    removed = store.clean_stale(root)
    assert sorted(p.name for p in removed) == sorted([stale.name, stale_file.name])
    assert (root / "deadbeef0123" / "thesis.tex").read_text() == "chapter 1"
    assert (root / ".tmp-foo" / "notes").read_text() == "mine"
    assert live.is_dir() and len(list(root.iterdir())) == 4


def test_load_policy_rebuilds_the_greedy_policy(tmp_path):
    spec = _specs(alphas=(0.8,), seeds=(0,))[0]
    sweep.run_sweep([spec], root=tmp_path, workers=1, progress=False)
    policy = store.load_policy(spec, tmp_path)
    direct = train.train(spec.agent, scenario=spec.scenario, episodes=5, seed=0)
    e = env.load(spec.scenario, seed=0)
    a = rollout.rollout(e, policy, seed=1)
    b = rollout.rollout(e, direct.policy(), seed=1)
    assert a["command_m_s"].tolist() == b["command_m_s"].tolist()


# --- executors -----------------------------------------------------------------------------
def test_runs_go_to_workers_in_batches_of_one_network_shape():
    dqn = grid("dqn", seeds=[0, 1, 2], vary={"alpha": [0.7, 0.8]}, hidden=(8, 8), **TINY)
    other = grid("dqn", seeds=[0], hidden=(6,), **TINY)
    q = _specs(alphas=(0.7,), seeds=(0, 1))
    work = executors.batches(q + dqn + other, 2)
    assert [len(b) for b in work] == [3, 3, 1, 1, 1]  # DQN first, split over the workers
    assert work[0] + work[1] == dqn and work[2] == other and work[3:] == [[q[0]], [q[1]]]
    assert executors.batches(q + dqn + other, 2) == work  # depends on the specs alone
    assert [len(b) for b in executors.batches(dqn, 1)] == [3, 3]  # about TARGET_BATCH each
    many = grid("dqn", seeds=list(range(15)), hidden=(8, 8), **TINY)
    assert [len(b) for b in executors.batches(many, 2)] == [4, 4, 4, 3]  # 2 rounds of 2
    assert max(len(b) for b in executors.batches(many * 3, 1)) <= executors.MAX_BATCH


def test_dask_executor_gives_the_local_table(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    specs = _specs(alphas=(0.7, 0.8), seeds=(0,)) + grid(
        "dqn",
        seeds=[0, 1, 2],
        hidden=(8, 8),
        gamma=0.9,
        alpha=0.7,
        prefill=100,
        memory=200,
        batch=20,
        **TINY,
    )
    local = sweep.run_sweep(specs, root=tmp_path / "local", workers=2, progress=False)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote = sweep.run_sweep(specs, root=tmp_path / "dask", client=client, progress=False)
    assert remote.attrs["sweep"]["executor"] == "dask"
    assert sorted(remote.attrs["sweep"]["computed"]) == sorted(s.key for s in specs)
    pd.testing.assert_frame_equal(_comparable(local), _comparable(remote))
    # Only the calling process wrote: every run directory is complete and has its run.json.
    for s in specs:
        info = json.loads((tmp_path / "dask" / s.key / "run.json").read_text())
        local_info = json.loads((tmp_path / "local" / s.key / "run.json").read_text())
        assert info["iterations"] == int(remote.loc[remote["key"] == s.key, "length"].sum())
        # The same batches (the 3 DQN seeds split over the 2 workers), each run on its own.
        assert (
            info["batch_size"]
            == local_info["batch_size"]
            == (1 if s.kind == "qlearning" else 2 if s.seed < 2 else 1)
        )
        assert info["physics_steps"] == local_info["physics_steps"] >= info["iterations"]
        assert info["workers"] == local_info["workers"] == 2


def test_executor_choice_follows_dask_scheduler(monkeypatch):
    monkeypatch.delenv(executors.DASK_ENV, raising=False)
    assert executors.resolve_executor(None, None, None) == "local"
    monkeypatch.setenv(executors.DASK_ENV, "tcp://127.0.0.1:8786")
    assert executors.resolve_executor(None, None, None) == "dask"
    assert executors.resolve_executor("local", None, None) == "local"
    with pytest.raises(SweepError, match="'executor'"):
        executors.resolve_executor("slurm", None, None)


def test_episode_columns_match_the_training_table():
    """Config columns that share a name with an episode column are prefixed ``agent_``."""
    assert tuple(EPISODE_COLUMNS) == tuple(train.COLUMNS)
    spec = RunSpec.make("dqn", "learnable", 2, 0, loss="huber")
    cols = spec.columns
    assert cols["agent_loss"] == "huber" and "loss" not in cols


def test_a_cached_runs_greedy_rollout_is_the_live_agents_bit_for_bit(tmp_path, monkeypatch):
    from replication import env, rollout, train
    from replication.runs import spec as spec_mod
    from replication.runs import store, sweep

    monkeypatch.setenv("REPLICATION_RESULTS", str(tmp_path))
    for kind, fields in (("qlearning", {"alpha": 0.7}), ("dqn", {"hidden": (8, 8), "prefill": 50})):
        s = spec_mod.RunSpec.make(kind, "learnable", 30, 3, {"max_iterations": 200}, **fields)
        sweep.run_sweep([s], progress=False)
        live = train.run(s.agent, s.scenario, s.episodes, s.seed).policy()
        cached = store.load_policy(s)
        a = rollout.rollout(env.load(s.scenario, seed=0), live, seed=11)
        b = rollout.rollout(env.load(s.scenario, seed=0), cached, seed=11)
        pd.testing.assert_frame_equal(a, b)
        if kind == "qlearning":  # the trained pi, not the first arg-max of Q
            assert np.array_equal(cached.pi, live.pi)


def test_a_sweep_holds_the_locks_of_the_runs_in_flight_only(tmp_path):
    """Each run's lock is taken when its batch goes to a worker and released once it is
    committed (it held one lock file open per run before any computed: issue 20)."""
    from replication.runs import pool

    root = tmp_path / "runs"
    specs = grid("qlearning", seeds=list(range(12)), vary={"alpha": [0.7, 0.8]}, **TINY)
    locks = str(root / store.LOCKS)
    most = []

    def held(spec, run_dir):
        fds = Path("/proc/self/fd")
        targets = [os.readlink(fds / fd) for fd in os.listdir(fds) if (fds / fd).is_symlink()]
        most.append(sum(t.startswith(locks) for t in targets))

    table = sweep.run_sweep(specs, root=root, workers=2, progress=False, on_result=held)
    assert table["key"].nunique() == 24 and len(most) == 24
    assert 1 <= max(most) <= pool.IN_FLIGHT * 2  # Q-learning batches hold one run each
