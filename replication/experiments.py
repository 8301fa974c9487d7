"""The paper's experiments as sweeps and rollouts, shared by the notebooks and the report.

Each figure's runs are defined once here, so a notebook and the report ask for the same
runs (the same keys) and the second finds them in the cache. The numbers are the
paper's (Section IV): Fig. 4 Q-learning, alpha 0.7 / 0.65 / 0.8, gamma 0.999; Fig. 6 DQN
2 x 20, gamma 0.999, alpha 0.65 / 0.7 / 0.8; Fig. 7 DQN 2 x 40, gamma 0.9 (the alphas are
not named; 0.7, the notebook's, and 0.8); Fig. 8 the classical controllers of the
authors' earlier paper beside a model-based LQR and the trained DQN.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from replication import controllers, scenarios, sweep
from replication import env as env_mod
from replication.agents import STANDARD_DQN
from replication.rollout import rollout
from replication.sweep import RunSpec

# --- the paper's settings ---------------------------------------------------------------
#: Fig. 4: Q-learning learning rates and discount (Section IV-A).
QLEARNING_ALPHAS: tuple[float, ...] = (0.7, 0.65, 0.8)
QLEARNING_GAMMA = 0.999
#: Fig. 6: DQN run 1 (Section IV-B): 2 x 20 ReLU, gamma 0.999, three alphas.
DQN_RUN1 = {"hidden": (20, 20), "gamma": 0.999, "alphas": (0.65, 0.7, 0.8)}
#: Fig. 7: DQN run 2: 2 x 40 ReLU, gamma 0.9; "both curves" -- 0.7 (the authors'
#: notebook) and 0.8.
DQN_RUN2 = {"hidden": (40, 40), "gamma": 0.9, "alphas": (0.7, 0.8)}
#: The trained policy shown beside the controllers in Fig. 8: DQN run 2 at alpha 0.7,
#: the configuration of the authors' notebook log.
FIG8_DQN = {"hidden": (40, 40), "gamma": 0.9, "alpha": 0.7}
#: The learners compared across scenarios (notebook 05): the best of each family at the
#: paper's settings, and the DQN again with the standard options.
SCENARIO_LEARNERS: dict[str, tuple[str, dict[str, Any]]] = {
    "Q-learning (alpha 0.8, gamma 0.999)": ("qlearning", {"alpha": 0.8, "gamma": 0.999}),
    "DQN 40x40 (alpha 0.7, gamma 0.9)": ("dqn", dict(FIG8_DQN)),
    # Beyond the paper: the same network with the standard DQN options, to show what the
    # authors' recipe (alpha-blended target, L1 loss, no target network) costs.
    "DQN 40x40, standard options": ("dqn", {**FIG8_DQN, **STANDARD_DQN}),
}
PAPER_EPISODES = 1500
PAPER_ITERATIONS = 2000


# --- training sweeps --------------------------------------------------------------------
def qlearning_specs(
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    alphas: Sequence[float] = QLEARNING_ALPHAS,
    gamma: float = QLEARNING_GAMMA,
    **fields: Any,
) -> list[RunSpec]:
    """Fig. 4: tabular Q-learning for each alpha and seed."""
    return sweep.grid(
        "qlearning",
        scenario=scenario,
        seeds=seeds,
        episodes=episodes,
        iterations=iterations,
        vary={"alpha": list(alphas)},
        gamma=gamma,
        **fields,
    )


def dqn_specs(
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    alphas: Sequence[float],
    hidden: Sequence[int],
    gamma: float,
    **fields: Any,
) -> list[RunSpec]:
    """A DQN architecture and discount for each alpha and seed (Figs. 6 and 7)."""
    return sweep.grid(
        "dqn",
        scenario=scenario,
        seeds=seeds,
        episodes=episodes,
        iterations=iterations,
        vary={"alpha": list(alphas)},
        hidden=tuple(int(h) for h in hidden),
        gamma=gamma,
        **fields,
    )


def ablations(base: str = "learnable", reference: str = "paper") -> dict[str, dict[str, Any]]:
    """``base`` as is, then with each of its documented deviations set back in turn.

    Returns:
        variant label -> scenario overrides of ``base``: ``{"learnable": {}, "learnable,
        com_x as paper": {"com_x": 0.0375}, ...}``, one per field of
        :data:`replication.scenarios.LEARNABLE_DEVIATIONS`.
    """
    ref, start = scenarios.get(reference), scenarios.get(base)
    out: dict[str, dict[str, Any]] = {base: {}}
    for name in scenarios.LEARNABLE_DEVIATIONS:
        if getattr(start, name) != getattr(ref, name):
            out[f"{base}, {name} as {reference}"] = {name: getattr(ref, name)}
    return out


def scenario_variants(
    names: Sequence[str], with_ablations: bool = True, base: str = "learnable"
) -> dict[str, tuple[str, dict[str, Any]]]:
    """Variant label -> (scenario, overrides): the named scenarios (empty: every registered
    one), then ``base``'s ablations."""
    names = list(names) or list(scenarios.names())
    out: dict[str, tuple[str, dict[str, Any]]] = {n: (n, {}) for n in names}
    if with_ablations:
        for label, over in ablations(base).items():
            out[label] = (base, over)
    return out


def scenario_specs(
    names: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    learners: Mapping[str, tuple[str, dict[str, Any]]] | None = None,
    with_ablations: bool = True,
    base: str = "learnable",
) -> list[tuple[RunSpec, str, str]]:
    """Every learner under every scenario variant, as ``(spec, learner, variant)``.

    Two variants can be the same physics (e.g. ``learnable`` with its only deviation set
    back *is* ``paper``): they share a run key and are trained once, but each keeps its
    own rows and label in the table.
    """
    learners = SCENARIO_LEARNERS if learners is None else learners
    out: list[tuple[RunSpec, str, str]] = []
    for variant, (scenario, over) in scenario_variants(names, with_ablations, base).items():
        for learner, (kind, fields) in learners.items():
            for s in sweep.grid(
                kind,
                scenario=scenario,
                seeds=seeds,
                episodes=episodes,
                iterations=iterations,
                overrides=over,
                **fields,
            ):
                out.append((s, learner, variant))
    return out


def run_scenarios(
    names: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    with_ablations: bool = True,
    base: str = "learnable",
    **sweep_kwargs,
) -> pd.DataFrame:
    """Notebook 05's runs: the tidy table with ``learner`` and ``variant`` columns first."""
    triples = scenario_specs(
        names, seeds, episodes, iterations, with_ablations=with_ablations, base=base
    )
    done = sweep.run_sweep([s for s, _, _ in triples], **sweep_kwargs)
    frames = []
    for spec, learner, variant in triples:  # one run may serve two variants: copy its rows
        t = done[done["key"] == spec.key].reset_index(drop=True)
        t.insert(0, "variant", variant)
        t.insert(0, "learner", learner)
        frames.append(t)
    table = pd.concat(frames, ignore_index=True)
    table.attrs.update(done.attrs)
    return table


def paper_specs(
    scenario: str, seeds: Sequence[int], episodes: int, iterations: int | None
) -> list[RunSpec]:
    """Every training run behind the report's claims (Figs. 4, 6, 7)."""
    return [
        *qlearning_specs(scenario, seeds, episodes, iterations),
        *dqn_specs(
            scenario,
            seeds,
            episodes,
            iterations,
            DQN_RUN1["alphas"],
            DQN_RUN1["hidden"],
            DQN_RUN1["gamma"],
        ),
        *dqn_specs(
            scenario,
            seeds,
            episodes,
            iterations,
            DQN_RUN2["alphas"],
            DQN_RUN2["hidden"],
            DQN_RUN2["gamma"],
        ),
    ]


def fig8_dqn_specs(
    scenario: str, seeds: Sequence[int], episodes: int, iterations: int | None
) -> list[RunSpec]:
    """The DQN runs whose greedy policies appear in Fig. 8 (one per seed)."""
    return dqn_specs(
        scenario,
        seeds,
        episodes,
        iterations,
        [FIG8_DQN["alpha"]],
        FIG8_DQN["hidden"],
        FIG8_DQN["gamma"],
    )


def trained_policies(specs: Sequence[RunSpec]) -> dict[int, Any]:
    """Seed -> greedy policy of each finished run (the runs must be in the cache)."""
    return {int(s.seed): sweep.load_policy(s) for s in specs}


# --- controllers ------------------------------------------------------------------------
def controller_policies(e: env_mod.BalanceEnvironment, model_lqr: bool = True) -> list:
    """PID, fuzzy P and LQR with the authors' gains, and the model-based LQR for ``e``."""
    policies = [controllers.PID(), controllers.FuzzyP(), controllers.AuthorsLQR()]
    if model_lqr:
        try:
            policies.append(controllers.ModelLQR(e))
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
            (e.g. from :func:`replication.sweep.load_policy`).
        recording: a :class:`replication.recording.Recording` to log the rollouts to.
        record_seeds: the seeds logged to ``recording`` (default: all).

    Returns:
        The rollout tables stacked, with ``controller`` and ``seed`` columns first and the
        ``q_values`` column dropped.
    """
    sweep.check_parameters(scenario=scenario, seeds=list(seeds))
    over = {} if iterations is None else {"max_iterations": int(iterations)}
    e = env_mod.load(scenario, seed=0, **over)
    base = controller_policies(e)
    frames = []
    record = set(seeds if record_seeds is None else record_seeds)
    for seed in seeds:
        policies = list(base)
        if learned is not None and seed in learned:
            policies.append(learned[seed])
        for p in policies:
            label = _controller_label(p)
            if recording is not None and seed in record:
                t = recording.rollout(label, e, p, seed=int(seed))
            else:
                t = rollout(e, p, seed=int(seed))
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
    """Per controller and seed: iterations held, whether it held to the cap, RMS pitch."""
    g = rollouts.groupby(["controller", "seed"], sort=False)
    out = g.agg(
        iterations_held=("reward", "sum"),
        iterations=("iteration", "max"),
        truncated=("truncated", "any"),
        rms_pitch_deg=("pitch_true_deg", lambda x: float((x**2).mean() ** 0.5)),
        max_abs_pitch_deg=("pitch_true_deg", lambda x: float(x.abs().max())),
        max_abs_command=("command_m_s", lambda x: float(x.abs().max())),
    ).reset_index()
    out["iterations_held"] = out["iterations_held"].astype(int)
    return out


def true_pitch_limit(scenario: str | scenarios.Scenario) -> float:
    """The scenario's pitch limit in true-pitch degrees: :func:`replication.env.true_pitch_limit`."""
    return env_mod.true_pitch_limit(scenario)
