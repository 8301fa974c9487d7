"""Every bad input of issue 8 stopped at the door: a clear, named error before any compute.

Each case is one parametrized test id (the issue's closing count is their number). The
cases are the issue's findings -- bounds on ``control_period``, seeds < 2**32, render
sizes within the 640 x 480 framebuffer, bools and wrong types where numbers are meant,
duplicate seeds, CLI options that need a value, unknown notebook parameters,
``min_seed_count`` >= 2, ``REPLICATION_WORKERS``, an unreachable ``DASK_SCHEDULER``, and
strict actions on both stepping paths and in the Gymnasium adapter -- plus their nearest
neighbours; and those of issue 20: counts the compiled loops or the physics cannot take
(``max_iterations`` >= 2**31, a replay of 10**7 + 1, a layer of 4097...), an empty
``REPLICATION_RESULTS``, ``REPLICATION_WORKERS='²'``, a non-tcp ``DASK_SCHEDULER`` or a
``tls://`` one without certificates, papermill's injected code, and the Gymnasium
adapter's numpy seed and step after the end.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
import warnings

import gymnasium
import numpy as np
import pytest
from papermill.translators import PythonTranslator

from replication import env, parameters, paths, pipeline, train
from replication.agents import make_config
from replication.runs import executors, spec, sweep
from replication.validation import (
    FRAMEBUFFER,
    ActionError,
    ConfigError,
    ParameterError,
    ReplicationError,
    ScenarioError,
    SettingError,
    SweepError,
)
from replication.world import gym_env, model

TINY = {"scenario": "learnable", "episodes": 5, "iterations": 50}


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed once the socket is


# --- values: each a (callable, error class, needle) ---------------------------------------
VALUES = {
    # control_period: 10**8 hung on the first step, 10**12 crashed inside mj_step.
    "control_period=10**8": (
        lambda: env.load("learnable", control_period=10**8),
        ScenarioError,
        "'control_period' is 100000000",
    ),
    "control_period=10**12": (
        lambda: env.load("learnable", control_period=10**12),
        ScenarioError,
        "an integer in [1, 10000]",
    ),
    "control_period=0": (
        lambda: env.load("learnable", control_period=0),
        ScenarioError,
        "'control_period' is 0",
    ),
    "control_period=True": (
        lambda: env.load("learnable", control_period=True),
        ScenarioError,
        "'control_period' is True",
    ),
    "control_period=1.5": (
        lambda: env.load("learnable", control_period=1.5),
        ScenarioError,
        "'control_period' is 1.5",
    ),
    "spec control_period=10**8": (
        lambda: spec.grid("qlearning", seeds=[0], overrides={"control_period": 10**8}, **TINY),
        SweepError,
        "'control_period'",
    ),
    # seeds: >= 2**32 overflowed in pyarrow or in _mt19937 after training.
    "train seed=2**32": (
        lambda: train.train("qlearning", episodes=1, seed=2**32),
        ConfigError,
        "'seed' is 4294967296",
    ),
    "train seed=2**70": (
        lambda: train.train("qlearning", episodes=1, seed=2**70),
        ConfigError,
        "an integer in [0, 4294967295]",
    ),
    "RunSpec seed=2**70": (
        lambda: spec.RunSpec.make("qlearning", "learnable", 5, 2**70),
        SweepError,
        "'seed' is 1180591620717411303424",
    ),
    "grid seeds=[2**32]": (
        lambda: spec.grid("qlearning", seeds=[2**32], **TINY),
        SweepError,
        "'seeds' is [4294967296]",
    ),
    "env.load seed=2**32": (
        lambda: env.load("learnable", seed=2**32),
        ScenarioError,
        "'seed' is 4294967296",
    ),
    "gym reset seed=2**32": (
        lambda: gym_env.BalanceRobotEnv("learnable").reset(seed=2**32),
        ReplicationError,
        "'seed' is 4294967296",
    ),
    "gym reset seed=-1": (
        lambda: gym_env.BalanceRobotEnv("learnable").reset(seed=-1),
        ReplicationError,
        "'seed' is -1",
    ),
    "parameter seeds=[2**32]": (
        lambda: parameters.check(seeds=[2**32]),
        ParameterError,
        "'seeds' is [4294967296]",
    ),
    "parameter seeds text '[4294967296]'": (
        lambda: parameters.check(seeds="[4294967296]"),
        ParameterError,
        "'seeds' is [4294967296]",
    ),
    "parameter seeds text '0,1'": (
        lambda: parameters.check(seeds="0,1"),
        ParameterError,
        "'seeds' is '0,1'",
    ),
    # render sizes: render_width > 640 crashed after fig1 was written.
    "render_width=641": (
        lambda: parameters.check(render_width=641),
        ParameterError,
        "an integer in [1, 640]",
    ),
    "render_height=481": (
        lambda: parameters.check(render_height=481),
        ParameterError,
        "an integer in [1, 480]",
    ),
    "render_width=0": (
        lambda: parameters.check(render_width=0),
        ParameterError,
        "'render_width' is 0",
    ),
    "render_width=True": (
        lambda: parameters.check(render_width=True),
        ParameterError,
        "'render_width' is True",
    ),
    "gym render_size=(481, 640)": (
        lambda: gym_env.BalanceRobotEnv("paper", render_size=(481, 640)),
        ReplicationError,
        "'render_size' is (481, 640)",
    ),
    "gym render_size=(480, 641)": (
        lambda: gym_env.BalanceRobotEnv("paper", render_size=(480, 641)),
        ReplicationError,
        "'render_size' is (480, 641)",
    ),
    "gym render_size=64": (
        lambda: gym_env.BalanceRobotEnv("paper", render_size=64),
        ReplicationError,
        "'render_size' is 64",
    ),
    # types: exploration=5 failed in the loop, hidden=None with "no len()", memory=True was 1.
    "exploration=5": (
        lambda: make_config("qlearning", exploration=5),
        ConfigError,
        "'exploration' is 5",
    ),
    "exploration={'strat': 1}": (
        lambda: make_config("qlearning", exploration={"strat": 1}),
        ConfigError,
        "unknown exploration field(s) 'strat'",
    ),
    "exploration={'start': 2}": (
        lambda: make_config("dqn", exploration={"start": 2}),
        ConfigError,
        "'exploration.start' is 2",
    ),
    "hidden=None": (lambda: make_config("dqn", hidden=None), ConfigError, "'hidden' is None"),
    "hidden=20": (lambda: make_config("dqn", hidden=20), ConfigError, "'hidden' is 20"),
    "memory=True": (lambda: make_config("dqn", memory=True), ConfigError, "'memory' is True"),
    "batch=True": (lambda: make_config("dqn", batch=True), ConfigError, "'batch' is True"),
    "alpha=True": (lambda: make_config("qlearning", alpha=True), ConfigError, "'alpha' is True"),
    "gamma='0.9'": (lambda: make_config("qlearning", gamma="0.9"), ConfigError, "'gamma' is '0.9'"),
    "train episodes=True": (
        lambda: train.train("qlearning", episodes=True),
        ConfigError,
        "'episodes' is True",
    ),
    "parameter moving_average=True": (
        lambda: parameters.check(moving_average=True),
        ParameterError,
        "'moving_average' is True",
    ),
    "parameter include_dqn=1": (
        lambda: parameters.check(include_dqn=1),
        ParameterError,
        "True or False",
    ),
    "workers=True": (lambda: executors.workers(True), SweepError, "'workers' is True"),
    "workers=0": (lambda: executors.workers(0), SweepError, "'workers' is 0"),
    # duplicate seeds silently duplicated rows.
    "grid seeds=[0, 0]": (
        lambda: spec.grid("qlearning", seeds=[0, 0], **TINY),
        SweepError,
        "repeated values",
    ),
    "parameter seeds=[0, 0]": (
        lambda: parameters.check(seeds=[0, 0]),
        ParameterError,
        "repeated values",
    ),
    "parameter seeds text '[1, 1]'": (
        lambda: parameters.check(seeds="[1, 1]"),
        ParameterError,
        "repeated values",
    ),
    # min_seed_count 0 let verdicts be decided on 1 seed.
    "min_seed_count=0": (
        lambda: parameters.check(min_seed_count=0),
        ParameterError,
        "'min_seed_count' is 0; allowed: an integer >= 2",
    ),
    "min_seed_count=1": (
        lambda: parameters.check(min_seed_count=1),
        ParameterError,
        "'min_seed_count' is 1",
    ),
    # issue 20: counts beyond what the loops (int64, but int32 tables) or the memory take.
    "max_iterations=2**31": (
        lambda: env.load("learnable", max_iterations=2**31),
        ScenarioError,
        "'max_iterations' is 2147483648; allowed: an integer in [1, 2147483647]",
    ),
    "spec iterations=2**63 (wrapped the C loop's cap)": (
        lambda: spec.grid(
            "qlearning", seeds=[0], scenario="learnable", episodes=5, iterations=2**63
        ),
        SweepError,
        "'iterations' is 9223372036854775808",
    ),
    "parameter iterations=2**31": (
        lambda: parameters.check(iterations=2**31),
        ParameterError,
        "an integer in [1, 2147483647]",
    ),
    "train episodes=2**31": (
        lambda: train.train("qlearning", episodes=2**31),
        ConfigError,
        "'episodes' is 2147483648",
    ),
    "RunSpec episodes=2**40": (
        lambda: spec.RunSpec.make("qlearning", "learnable", 2**40, 0),
        SweepError,
        "'episodes' is 1099511627776",
    ),
    "memory=10**7+1": (
        lambda: make_config("dqn", memory=10**7 + 1),
        ConfigError,
        "'memory' is 10000001; allowed: an integer in [1, 10000000]",
    ),
    "hidden=(4097,)": (
        lambda: make_config("dqn", hidden=(4097,)),
        ConfigError,
        "'hidden' is (4097,)",
    ),
    "parameter hidden=[5000]": (
        lambda: parameters.check(run1_hidden=[5000]),
        ParameterError,
        "each an integer in [1, 4096]",
    ),
    "batch=2**31": (lambda: make_config("dqn", batch=2**31), ConfigError, "'batch' is 2147483648"),
    "prefill=2**31": (
        lambda: make_config("dqn", prefill=2**31),
        ConfigError,
        "'prefill' is 2147483648; allowed: an integer in [0, 2147483647]",
    ),
    "updates_per_step=2**63": (
        lambda: make_config("dqn", updates_per_step=2**63),
        ConfigError,
        "'updates_per_step' is 9223372036854775808",
    ),
    "pitch_bins=10**5+1": (
        lambda: make_config("qlearning", pitch_bins=10**5 + 1),
        ConfigError,
        "'pitch_bins' is 100001; allowed: an integer in [2, 100000]",
    ),
    # unknown notebook parameters (papermill only warned): in the kernel's validation cell.
    "injected alpah": (
        lambda: parameters.check({"In": ["", "# Parameters\nalpah = 0.5\n"]}, alphas=[0.7]),
        ParameterError,
        "unknown parameter(s) 'alpah'; allowed: alphas",
    ),
    "injected alpha in a notebook of alphas": (
        lambda: parameters.check({"In": ["# Parameters\nalpha = 0.5\n"]}, alphas=[0.7], seeds=[0]),
        ParameterError,
        "unknown parameter(s) 'alpha'",
    ),
}


@pytest.mark.parametrize("case", sorted(VALUES))
def test_bad_value_is_refused_by_name(case):
    make, error, needle = VALUES[case]
    with pytest.raises(error) as err:
        make()
    assert needle in str(err.value)


def test_the_framebuffer_bound_is_the_models():
    xml = model.robot_xml(env.get("paper").model_params)
    width, height = (
        int(re.search(f'{k}="(\\d+)"', xml).group(1)) for k in ("offwidth", "offheight")
    )
    assert (width, height) == FRAMEBUFFER


def test_list_parameters_accept_json_or_yaml_text():
    """What ``papermill -p seeds '[0, 1]'`` passes is a string: parsed, then checked."""
    got = parameters.check(seeds="[0, 1]", compared_scenarios="[paper, learnable]", alphas="[0.7]")
    assert got == {"seeds": [0, 1], "compared_scenarios": ["paper", "learnable"], "alphas": [0.7]}
    assert parameters.check(seeds=[3]) == {"seeds": [3]}
    assert parameters.check({"In": ["# Parameters\nseeds = [0]\n"]}, seeds=[0]) == {"seeds": [0]}
    assert parameters.check({"In": ["x = 1"]}, seeds=[0]) == {"seeds": [0]}  # no papermill cell


def test_a_notebook_namespace_declares_its_parameters_by_annotation():
    """``check(globals())``: the parameters cell's annotated names, their current values."""
    ns = {"__annotations__": {"seeds": list, "episodes": int}, "seeds": "[0, 2]", "episodes": 5}
    ns["In"] = ["seeds: list = [0]\nepisodes: int = 5\n", "# Parameters\nseeds = '[0, 2]'\n"]
    assert parameters.check(ns) == {"seeds": [0, 2], "episodes": 5}
    with pytest.raises(ParameterError, match=r"parameter 'episodes' is 0"):
        parameters.check({**ns, "episodes": 0})
    with pytest.raises(ParameterError, match=r"alpah"):  # injected but not declared
        parameters.check({**ns, "In": ["# Parameters\nalpah = 0.5\n"]})
    with pytest.raises(ParameterError, match=r"no declared parameters"):
        parameters.check({"seeds": [0]})


# --- environment variables ----------------------------------------------------------------
@pytest.mark.parametrize("value", ["abc", "0", "-1", "1.5", " 2x", "²", "٣"])
def test_bad_replication_workers_is_refused(monkeypatch, value):
    """``'²'.isdigit()`` is True and ``int('٣')`` is 3: both refused by name, not a bare
    ValueError or a silent 3."""
    monkeypatch.setenv(executors.WORKERS_ENV, value)
    with pytest.raises(SettingError, match=r"environment variable 'REPLICATION_WORKERS' is"):
        executors.workers(None)


def test_replication_workers_is_capped_at_the_cores(monkeypatch):
    monkeypatch.setenv(executors.WORKERS_ENV, "99999")
    assert executors.workers(None) == os.cpu_count()
    assert executors.workers(10**6) == os.cpu_count()


@pytest.mark.parametrize(
    "address",
    [
        "tcp://127.0.0.1:{port}",
        "127.0.0.1:{port}",
        "tcp://host-without-port",
        "tcp://127.0.0.1:notaport",
        "inproc://127.0.0.1:{port}",  # another transport: no longer left to Dask's 30 s
        "ucx://127.0.0.1:{port}",
        "ws://127.0.0.1:{port}",
    ],
)
def test_unreachable_or_malformed_dask_scheduler_fails_at_once(monkeypatch, address):
    monkeypatch.setenv(executors.DASK_ENV, address.format(port=_closed_port()))
    t0 = time.perf_counter()
    with pytest.raises(SettingError, match="environment variable 'DASK_SCHEDULER' is"):
        executors.check_scheduler()
    assert time.perf_counter() - t0 < executors.DASK_TIMEOUT_S + 1


def test_a_tls_scheduler_without_dasks_tls_settings_fails_at_once(monkeypatch, tmp_path):
    for name in executors.DASK_TLS_ENV:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("DASK_CONFIG", str(tmp_path))  # no user config with certificates
    with socket.socket() as listener:  # something answers: the settings are what fail
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        monkeypatch.setenv(executors.DASK_ENV, f"tls://127.0.0.1:{listener.getsockname()[1]}")
        with pytest.raises(SettingError, match="missing: DASK_DISTRIBUTED__COMM__TLS__CA_FILE"):
            executors.check_scheduler()
        monkeypatch.setenv(executors.DASK_TLS_ENV[0], str(tmp_path / "no-ca.pem"))
        monkeypatch.setenv(executors.DASK_TLS_ENV[1], str(tmp_path / "no-cert.pem"))
        monkeypatch.setenv(executors.DASK_TLS_ENV[2], str(tmp_path / "no-key.pem"))
        with pytest.raises(SettingError, match="readable TLS files"):
            executors.check_scheduler()


def test_sweep_contacts_the_scheduler_before_any_compute(monkeypatch, tmp_path):
    monkeypatch.setenv(executors.DASK_ENV, f"tcp://127.0.0.1:{_closed_port()}")
    with pytest.raises(SettingError, match="Connection refused"):
        sweep.run_sweep(
            spec.grid("qlearning", seeds=[0], **TINY), root=tmp_path / "runs", progress=False
        )
    assert not (tmp_path / "runs").exists()


def test_pipeline_checks_everything_before_the_first_notebook(monkeypatch, tmp_path):
    monkeypatch.setenv("REPLICATION_RESULTS", str(tmp_path / "results"))
    ok = dict(pipeline.QUICK_SETTINGS)
    bad = [
        ({**ok, "seeds": [2**32]}, ParameterError, "'seeds' is [4294967296]"),
        ({**ok, "seeds": [0, 0]}, ParameterError, "repeated values"),
        ({**ok, "episodes": True}, ParameterError, "'episodes' is True"),
    ]
    for settings, error, needle in bad:
        with pytest.raises(error, match=re.escape(needle)):
            pipeline.run(settings)
    with pytest.raises(ParameterError, match="unknown notebook"):
        pipeline.run(ok, only=["02_x"])
    monkeypatch.setenv(executors.WORKERS_ENV, "0")
    with pytest.raises(SettingError, match="REPLICATION_WORKERS"):
        pipeline.run(ok)
    assert not (tmp_path / "results").exists()  # nothing written, nothing computed


@pytest.mark.parametrize("value", ["", "  "])
def test_an_empty_results_path_is_refused_not_the_committed_results(monkeypatch, value, capsys):
    monkeypatch.setenv(paths.RESULTS_ENV, value)
    with pytest.raises(SettingError, match="'REPLICATION_RESULTS' is '.*'; allowed: a directory"):
        paths.results()
    before = sorted(p.name for p in (paths.REPO_ROOT / "results").iterdir())
    assert pipeline.main(["--only", "02_qlearning"]) == 1
    err = capsys.readouterr().err
    assert "SettingError: environment variable 'REPLICATION_RESULTS'" in err
    assert "Traceback" not in err
    assert sorted(p.name for p in (paths.REPO_ROOT / "results").iterdir()) == before


def test_the_pipeline_hands_its_kernels_one_absolute_results_and_cache(monkeypatch, tmp_path):
    """A relative path is resolved once, from where the pipeline started, for kernels that
    run in notebooks/ (it split the tree between the repository root and notebooks/)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(paths.RESULTS_ENV, "rel/results")
    monkeypatch.setenv("REPLICATION_CACHE", "rel/cache")
    seen = {}

    def execute(name, settings, stream=True, **kw):  # what a kernel in notebooks/ sees
        code = "from replication import paths; print(paths.results())"
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=paths.NOTEBOOKS, capture_output=True, text=True
        )
        seen.update(kernel=out.stdout.strip(), cache=os.environ["REPLICATION_CACHE"])
        return tmp_path / "rel/results/notebooks" / f"{name}.ipynb"

    monkeypatch.setattr(pipeline, "execute", execute)
    monkeypatch.setattr(pipeline.speed, "bare_step_us", lambda scenario: 1.0)
    settings = {"scenario": "learnable", "seeds": [0], "episodes": 5, "iterations": 50}
    log = pipeline.run(settings, only=["02_qlearning"])
    assert seen == {"kernel": str(tmp_path / "rel/results"), "cache": str(tmp_path / "rel/cache")}
    assert log["results"] == str(tmp_path / "rel/results")
    assert (tmp_path / "rel/results/pipeline.json").is_file()
    assert os.environ[paths.RESULTS_ENV] == "rel/results"  # this process's own, restored


def test_pipeline_refuses_a_parameter_the_notebook_does_not_declare(monkeypatch, tmp_path):
    """Before the kernel starts (papermill itself would only warn and use the default)."""
    monkeypatch.setenv("REPLICATION_RESULTS", str(tmp_path / "results"))
    t0 = time.perf_counter()
    with pytest.raises(
        ParameterError,
        match=r"unknown parameter\(s\) of notebook 02_qlearning 'alpah'; allowed: scenario, seeds",
    ):
        pipeline.execute(
            "02_qlearning", {"seeds": [0], "alpah": 0.5}, output_dir=tmp_path, stream=False
        )
    assert time.perf_counter() - t0 < 30  # no kernel was started
    assert not list(tmp_path.glob("*.ipynb"))


# --- the command line ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--seeds"], "argument --seeds: expected at least one argument"),
        (["--only"], "argument --only: expected at least one argument"),
        (["--only", "02_qlearning", "--seeds"], "argument --seeds: expected at least one argument"),
        (["--only", "02_x"], "argument --only: invalid choice: '02_x'"),
        (["--episodes"], "argument --episodes: expected one argument"),
        (["--episodes", "many"], "argument --episodes: invalid int value"),
        (["--scenario"], "argument --scenario: expected one argument"),
    ],
)
def test_cli_options_that_need_a_value(argv, needle, capsys):
    with pytest.raises(SystemExit) as err:
        pipeline.main(argv)
    assert err.value.code == 2
    assert needle in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, needle",
    [(["--seeds", "x"], "--seeds: 'x' is not an integer"), (["--seeds", ","], "'seeds' is []")],
)
def test_cli_bad_seeds(argv, needle, capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("REPLICATION_RESULTS", str(tmp_path / "results"))
    try:
        code = pipeline.main(argv)
    except SystemExit as err:
        code = err.code
        assert needle in str(code)
    else:
        assert code == 1 and needle in capsys.readouterr().err
    assert not (tmp_path / "results").exists()


# --- actions ------------------------------------------------------------------------------
BAD_ACTIONS = {
    "[1, 2, 3]": [1, 2, 3],
    "2x2 array": np.zeros((2, 2)),
    "'0.5'": "0.5",
    "True": True,
    "1+2j": 1 + 2j,
    "[]": [],
    "array([True])": np.array([True]),
    "None": None,
    "nan": np.nan,
    "[inf]": [np.inf],
    "[1, [2, 3]]": [1, [2, 3]],
}


@pytest.mark.parametrize("fast", [True, False], ids=["fast", "dm_control"])
@pytest.mark.parametrize("case", sorted(BAD_ACTIONS))
def test_step_accepts_only_a_finite_real_scalar_or_size_1_array(case, fast):
    e = env.load("learnable", seed=0, fast=fast)
    e.reset()
    t = e.physics.data.time
    with pytest.raises(ActionError, match="action 'wheel_velocity_command' is"):
        e.step(BAD_ACTIONS[case])
    assert e.physics.data.time == t  # nothing was simulated
    assert e.step(np.array([0.5])).mid() and e.step(0.5).mid() and e.step([[0.5]]).mid()


BAD_GYM_ACTIONS = {
    "discrete -1": ("discrete", -1),  # ran action 9
    "discrete 2.7": ("discrete", 2.7),  # ran action 2
    "discrete 10": ("discrete", 10),  # IndexError
    "discrete True": ("discrete", True),
    "discrete '3'": ("discrete", "3"),
    "discrete array([3])": ("discrete", np.array([3])),
    "continuous [250]": ("continuous", np.array([250.0], np.float32)),
    "continuous scalar 3": ("continuous", 3.0),
    "continuous [nan]": ("continuous", np.array([np.nan], np.float32)),
    "continuous [[0.5]]": ("continuous", [[0.5]]),
    "continuous '0.5'": ("continuous", "0.5"),
    "normalized [1.5]": ("normalized", np.array([1.5], np.float32)),
    "normalized [-1.01]": ("normalized", [-1.01]),
}


@pytest.mark.parametrize("case", sorted(BAD_GYM_ACTIONS))
def test_gym_rejects_actions_outside_its_action_space(case):
    kind, action = BAD_GYM_ACTIONS[case]
    e = gym_env.BalanceRobotEnv("learnable", actions=kind)
    e.reset(seed=0)
    t = e.dm_env.physics.data.time
    with pytest.raises(ActionError, match="allowed: an"):
        e.step(action)
    assert e.dm_env.physics.data.time == t
    with warnings.catch_warnings():  # gymnasium warns when it casts a list
        warnings.simplefilter("ignore")
        assert not e.action_space.contains(action) or isinstance(action, bool)
    e.step(e.action_space.sample())  # what the space holds still steps


# --- the Gymnasium adapter (issue 20) -------------------------------------------------------
def test_gym_reset_takes_a_numpy_integer_seed():
    a = gym_env.BalanceRobotEnv("learnable")
    b = gym_env.BalanceRobotEnv("learnable")
    obs_a, _ = a.reset(seed=np.int64(5))
    obs_b, _ = b.reset(seed=5)
    np.testing.assert_array_equal(obs_a, obs_b)
    for _ in range(3):
        np.testing.assert_array_equal(a.step(3)[0], b.step(3)[0])


@pytest.mark.parametrize("how", ["terminated", "truncated"])
def test_gym_step_after_the_end_needs_a_reset(how):
    """Gymnasium's convention: stepping an ended episode is an error, not a silent step."""
    e = gym_env.BalanceRobotEnv("learnable", max_iterations=5 if how == "truncated" else 2000)
    e.reset(seed=0)
    action = 9 if how == "terminated" else 4  # full speed one way falls; near 0 holds 5
    for _ in range(2000):
        _, _, terminated, truncated, _ = e.step(action)
        if terminated or truncated:
            break
    assert (terminated, truncated) == (how == "terminated", how == "truncated")
    t = e.dm_env.physics.data.time
    with pytest.raises(gymnasium.error.ResetNeeded, match=f"the episode {how} at iteration"):
        e.step(action)
    assert e.dm_env.physics.data.time == t  # nothing was simulated
    e.reset(seed=1)
    e.step(action)


# --- papermill's injected parameters (issue 20) ---------------------------------------------
INJECTED_ATTACKS = {
    "code in a name": {"x=__import__('os').getpid();y": 1},
    "a name on a line of its own": {"seeds\nimport os\nz": 1},
    "a !!binary value": {"seeds": b'"+str(__import__("os").getpid())+"'},
    "a dunder name": {"__builtins__": 1},
}


@pytest.mark.parametrize("case", sorted(INJECTED_ATTACKS))
def test_papermills_injected_code_is_refused_before_it_runs(case):
    source = PythonTranslator.codify(INJECTED_ATTACKS[case])  # what papermill injects
    assert source.startswith("# Parameters\n")
    assert parameters.injected_refusal(source) is not None
    with pytest.raises(ParameterError, match="injected parameters were refused before they ran"):
        parameters.guard_injected(source.splitlines(keepends=True))


def test_papermills_plain_parameters_pass_the_guard():
    given = {
        "seeds": "[0, 1]",
        "episodes": 50,
        "alpha": 0.7,
        "scenario": 'a "quoted" name',
        "include_dqn": False,
        "iterations": None,
        "offset": -3,
        "hidden": [20, 20],
    }
    source = PythonTranslator.codify(given)
    assert parameters.injected_refusal(source) is None
    lines = source.splitlines(keepends=True)
    assert parameters.guard_injected(lines) == lines
    namespace = {}
    exec(source, namespace)  # noqa: S102 - the literal lines the guard let through
    assert {k: namespace[k] for k in given} == given
    other = ["x = __import__('os')\n"]  # not papermill's cell: not the guard's business
    assert parameters.guard_injected(other) == other
