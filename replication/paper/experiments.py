"""The paper's experiments as runs and rollouts, shared by the notebooks and the report.

Each figure's runs are built here from its :mod:`~replication.paper.settings` record, so a
notebook and the report ask for the same runs (the same keys) and the second finds them in
the store. Fig. 8's rollouts (the classical controllers of the authors' earlier paper
beside a model-based LQR and the trained DQN) are written by notebook 04 to
:func:`rollouts_path` for each scenario it is given; the report (notebook 07) reads them
back with :func:`fig8_rollouts` and computes only what is missing.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replication import controllers, files, model_lqr, parameters, paths
from replication import env as env_mod
from replication.agents import STANDARD_DQN
from replication.analysis import measures
from replication.paper.settings import (
    CLAIMED,
    FIG4_QLEARNING,
    FIG8_DQN,
    QLEARNING_WRITTEN_MAXIMUM,
    Setting,
)
from replication.rollout import rollout
from replication.runs import store
from replication.runs.spec import RunSpec, grid
from replication.runs.sweep import run_sweep
from replication.world import scenarios

#: The learners compared across scenarios (notebook 05): the best of each family at the
#: paper's settings, and the DQN again with the standard options. The first two are also
#: the learners of the ablations (:data:`ABLATION_LEARNERS`); the second is the
#: configuration of the authors' notebook log (the match's DQN fingerprints).
SCENARIO_LEARNERS: dict[str, tuple[str, dict[str, Any]]] = {
    "Q-learning (alpha 0.8, gamma 0.999)": ("qlearning", {"alpha": 0.8, "gamma": 0.999}),
    "DQN 40x40 (alpha 0.7, gamma 0.9)": ("dqn", {**FIG8_DQN.fields, "alpha": FIG8_DQN.alphas[0]}),
    # Beyond the paper: the same network with the standard DQN options, to show what the
    # authors' recipe (alpha-blended target, L1 loss, no target network) costs.
    "DQN 40x40, standard options": (
        "dqn",
        {**FIG8_DQN.fields, "alpha": FIG8_DQN.alphas[0], **STANDARD_DQN},
    ),
}


#: The paper's own learners: the ablation variants train these.
ABLATION_LEARNERS = dict(list(SCENARIO_LEARNERS.items())[:2])
#: The learner whose runs give a variant's DQN-log fingerprints (the authors' notebook's).
LOG_LEARNER = list(SCENARIO_LEARNERS)[1]
#: Per scenario, how its classical controllers run when it differs from how its learners
#: are trained. The authors' controller nodes (``src/SelfBalance*.py``) were IMU callbacks:
#: one command per IMU message, i.e. per physics step, with physics never paused; so in
#: ``gazebo`` they get one physics step per iteration and no paused reset.
CONTROLLER_OVERRIDES: dict[str, dict[str, Any]] = {
    "gazebo": {"steps_per_iteration": (), "control_period": 1, "stale_first_reading": None},
}


# --- training runs ----------------------------------------------------------------------
def specs(
    setting: Setting,
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    **fields: Any,
) -> list[RunSpec]:
    """A figure's runs: its fixed fields, each of its alphas, each seed."""
    return grid(
        setting.kind,
        scenario=scenario,
        seeds=seeds,
        episodes=episodes,
        iterations=iterations,
        vary={"alpha": list(setting.alphas)},
        **setting.fields,
        **fields,
    )


def paper_specs(
    scenario: str, seeds: Sequence[int], episodes: int, iterations: int | None
) -> list[RunSpec]:
    """Every training run behind the report's claims (Figs. 4, 6, 7), and Fig. 4's again at
    the 200-iteration cap the paper writes as Q-learning's maximum."""
    return [
        *(s for setting in CLAIMED for s in specs(setting, scenario, seeds, episodes, iterations)),
        *specs(FIG4_QLEARNING, scenario, seeds, episodes, QLEARNING_WRITTEN_MAXIMUM),
    ]


def trained_policies(runs: Sequence[RunSpec]) -> dict[int, Any]:
    """Seed -> greedy policy of each finished run (the runs must be in the store)."""
    return {int(s.seed): store.load_policy(s) for s in runs}


# --- scenarios and the ablation of `learnable` -----------------------------------------------
def ablations(base: str = "learnable") -> dict[str, dict[str, Any]]:
    """``base`` as is, then with each of its mechanisms undone in turn
    (:data:`replication.world.scenarios.ABLATIONS`).

    Returns:
        variant label -> scenario overrides of ``base``: ``{"gazebo": {}, "gazebo, no
        velocity reset": {"velocity_reset": False, "servo_gain": 0.1}, ...}``.
    """
    out: dict[str, dict[str, Any]] = {base: {}}
    for label, over in scenarios.ABLATIONS[base].items():
        out[f"{base}, {label}"] = dict(over)
    return out


def scenario_variants(
    names: Sequence[str], bases: Sequence[str] = ("gazebo", "learnable")
) -> dict[str, tuple[str, dict[str, Any]]]:
    """Variant label -> (scenario, overrides): the named scenarios (empty: every registered
    one), then the ablation of each of ``bases``."""
    names = list(names) or list(scenarios.names())
    out: dict[str, tuple[str, dict[str, Any]]] = {n: (n, {}) for n in names}
    for base in bases:
        for label, over in ablations(base).items():
            out[label] = (base, over)
    return out


def scenario_specs(
    names: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    learners: Mapping[str, tuple[str, dict[str, Any]]] | None = None,
    bases: Sequence[str] = ("gazebo", "learnable"),
) -> list[tuple[RunSpec, str, str]]:
    """Every learner under every scenario variant, as ``(spec, learner, variant)``.

    The registered scenarios get every learner of :data:`SCENARIO_LEARNERS`; the ablation
    variants the paper's own learners (:data:`ABLATION_LEARNERS`), since the ablation asks
    which mechanism makes the paper's results possible. Two variants can be the same
    physics (e.g. ``learnable`` with its only deviation set back *is* ``paper``): they share
    a run key and are trained once, but each keeps its own rows and label in the table.
    """
    out: list[tuple[RunSpec, str, str]] = []
    for variant, (scenario, over) in scenario_variants(names, bases).items():
        chosen = learners or (ABLATION_LEARNERS if over else SCENARIO_LEARNERS)
        for learner, (kind, fields) in chosen.items():
            runs = grid(
                kind,
                scenario=scenario,
                seeds=seeds,
                episodes=episodes,
                iterations=iterations,
                overrides=over,
                **fields,
            )
            out += [(s, learner, variant) for s in runs]
    return out


def run_scenarios(
    names: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    bases: Sequence[str] = ("gazebo", "learnable"),
    learners: Mapping[str, tuple[str, dict[str, Any]]] | None = None,
    compute: bool = True,
    **sweep_kwargs,
) -> pd.DataFrame:
    """Notebook 05's runs: the tidy table with ``learner`` and ``variant`` columns first
    (``learners``: only these, else :func:`scenario_specs`' choice); ``compute=False``
    reads them from the store and computes none (a missing run is an error)."""
    triples = scenario_specs(names, seeds, episodes, iterations, learners, bases)
    specs_ = [s for s, _, _ in triples]
    done = run_sweep(specs_, **sweep_kwargs) if compute else store.load_table(specs_)
    frames = []
    for spec, learner, variant in triples:  # one run may serve two variants: copy its rows
        t = done[done["key"] == spec.key].reset_index(drop=True)
        t.insert(0, "variant", variant)
        t.insert(0, "learner", learner)
        frames.append(t)
    table = pd.concat(frames, ignore_index=True)
    table.attrs.update(done.attrs)
    return table


# --- controllers (Fig. 8) ---------------------------------------------------------------------
def controller_policies(e: env_mod.BalanceEnvironment, with_model_lqr: bool = True) -> list:
    """PID, fuzzy P and LQR with the authors' gains, and the model-based LQR for ``e``."""
    policies = [controllers.PID(), controllers.FuzzyP(), controllers.AuthorsLQR()]
    if with_model_lqr:
        try:
            policies.append(model_lqr.ModelLQR(e))
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as err:
            warnings.warn(f"model LQR unavailable in {e.scenario.name}: {err}", stacklevel=2)
    return policies


def controller_rollouts(
    scenario: str,
    seeds: Sequence[int],
    iterations: int | None,
    learned: Mapping[int, Any] | None = None,
    recording=None,
    record_seeds: Sequence[int] | None = None,
) -> pd.DataFrame:
    """One episode per controller and seed (the seed draws the initial tilt).

    Args:
        scenario: a registered scenario name.
        seeds: rollout seeds.
        iterations: the iteration cap (scenario override ``max_iterations``).
        learned: seed -> a trained greedy policy to roll out beside the controllers
            (e.g. from :func:`trained_policies`).
        recording: a :class:`replication.outputs.recording.Recording` to log the rollouts to.
        record_seeds: the seeds logged to ``recording`` (default: all).

    Returns:
        The rollout tables stacked, with ``controller`` and ``seed`` columns first and the
        ``q_values`` column dropped.
    """
    parameters.check(scenario=scenario, seeds=list(seeds))
    over = {} if iterations is None else {"max_iterations": int(iterations)}
    e = env_mod.load(scenario, seed=0, **over)  # the learners' world
    e_ctrl = env_mod.load(scenario, seed=0, **over, **CONTROLLER_OVERRIDES.get(scenario, {}))
    base = controller_policies(e_ctrl)
    frames = []
    record = set(seeds if record_seeds is None else record_seeds)
    for seed in seeds:
        policies = [(p, e_ctrl) for p in base]
        if learned is not None and seed in learned:
            policies.append((learned[seed], e))
        for p, world in policies:
            label = _controller_label(p)
            if recording is not None and seed in record:
                t = recording.rollout(label, world, p, seed=int(seed))
            else:
                t = rollout(world, p, seed=int(seed))
            t = t.drop(columns=["q_values"], errors="ignore")
            t.insert(0, "seed", int(seed))
            t.insert(0, "controller", label)
            frames.append(t)
    out = pd.concat(frames, ignore_index=True)
    out.attrs = {"scenario": scenario}
    return out


def _controller_label(policy) -> str:
    name = policy.name
    return name.rsplit(" seed ", 1)[0] if " seed " in name else name


def rollout_summary(rollouts: pd.DataFrame) -> pd.DataFrame:
    """Per controller and seed: iterations held, whether it held to the cap, the largest
    pitch and command, RMS pitch, and the time until the pitch stays within 1 degree."""
    g = rollouts.groupby(["controller", "seed"], sort=False)
    out = g.agg(
        iterations_held=("reward", "sum"),
        iterations=("iteration", "max"),
        truncated=("truncated", "any"),
        max_abs_pitch_deg=("pitch_true_deg", lambda x: float(x.abs().max())),
        max_abs_command=("command_m_s", lambda x: float(x.abs().max())),
    ).reset_index()
    out["iterations_held"] = out["iterations_held"].astype(int)
    out["rms_pitch_deg"] = [measures.rms_pitch(r)[0] for _, r in g]
    out["settling_time_s"] = [measures.settling_time(r) for _, r in g]
    return out


def rollouts_path(scenario: str) -> Path:
    """Where notebook 04 writes a scenario's Fig. 8 rollouts: ``data/04_rollouts_<scenario>.parquet``."""
    return paths.data() / f"04_rollouts_{scenario}.parquet"


def _settings(scenario, seeds, episodes, iterations, include_dqn) -> dict[str, Any]:
    """What a saved rollout table was made with (its ``attrs``; ``episodes`` None: no DQN)."""
    return {
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "iterations": iterations,
        "episodes": int(episodes) if include_dqn else None,
    }


def run_fig8(
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    include_dqn: bool = True,
    recording=None,
    record_seeds: Sequence[int] | None = None,
) -> pd.DataFrame:
    """Fig. 8's rollouts in ``scenario``, written to :func:`rollouts_path`.

    The controllers, and with ``include_dqn`` the greedy policy of Fig. 8's DQN for each
    seed (its runs from the store, trained if missing), one episode per seed.
    """
    learned = None
    if include_dqn:
        runs = specs(FIG8_DQN, scenario, seeds, episodes, iterations)
        run_sweep(runs)
        learned = trained_policies(runs)
    table = controller_rollouts(
        scenario, seeds, iterations, learned=learned, recording=recording, record_seeds=record_seeds
    )
    table.attrs = _settings(scenario, seeds, episodes, iterations, include_dqn)
    files.write_table(table, rollouts_path(scenario))
    return table


def saved_fig8(
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    include_dqn: bool = True,
) -> pd.DataFrame | None:
    """The rollouts :func:`run_fig8` wrote for exactly these settings, else None."""
    path = rollouts_path(scenario)
    if not path.is_file():
        return None
    table = pd.read_parquet(path)
    wanted = _settings(scenario, seeds, episodes, iterations, include_dqn)
    return table if table.attrs == wanted else None


def fig8_rollouts(
    scenario: str, seeds: Sequence[int], episodes: int, iterations: int | None
) -> pd.DataFrame:
    """Fig. 8's rollouts with the DQN: what notebook 04 wrote, or computed (and written)
    now if it wrote none for these settings."""
    saved = saved_fig8(scenario, seeds, episodes, iterations)
    return saved if saved is not None else run_fig8(scenario, seeds, episodes, iterations)
