"""The authors' DQN beside Stable-Baselines3 DQN and PPO on the same environment, over seeds.

    .venv/bin/python examples/peers.py --scenario learnable --seeds 0 1 2 3 4 --out docs/peers
    .venv/bin/python examples/peers.py --learners authors-dqn sb3-ppo --seeds 0 --steps 20000

Every learner trains on one scenario with the paper's ten wheel velocities and its
2000-iteration cap, then runs ``--episodes`` greedy episodes from the same initial tilts
(``reset(seed=EVAL_SEED + k)`` of the Gymnasium adapter, the tilts ``env.load(scenario,
seed=...)`` draws). The learners (:data:`LEARNERS`):

* ``authors-dqn``: the authors' recipe (:mod:`replication.train`; 2 x 40 ReLU, gamma 0.9,
  alpha 0.7, their notebook's), ``--dqn-episodes`` episodes (paper: 1500), observing the
  pitch reading as they did;
* ``authors-dqn-budget``: the same run stopped after the episode in which its
  environment steps (pre-fill included) first reach ``--steps``, SB3's budget (with the
  authors' exploration schedule a shorter run is the longer run's first episodes: the
  script checks its table against the full run's);
* ``sb3-dqn``: SB3 DQN with SB3's defaults; ``sb3-dqn-zoo``: SB3 DQN with rl-baselines3-zoo's
  CartPole-v1 settings (:data:`ZOO_CARTPOLE_DQN`); ``sb3-ppo``: SB3 PPO with SB3's
  defaults; each for ``--steps`` environment steps, observing the pitch reading divided
  by its bound (``normalize=True``; add the pitch rate with ``--pitch-rate``).

Writes ``<out>/<scenario>.json`` (settings and one record per learner and seed),
``<out>/<scenario>.csv`` (one row per greedy episode) and ``<out>/<scenario>.md`` (the
summary table). Reports steps and outcomes; it measures no time.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import gymnasium
import numpy as np
import pandas as pd
import torch
from stable_baselines3 import DQN, PPO

import replication
from replication import files, train
from replication.world import scenarios
from replication.world.task import PAPER_ACTIONS

#: The greedy episodes' tilt seeds start here (as in examples/ppo_balance.py).
EVAL_SEED = 10_000
#: The authors' DQN: their notebook's network and blend (paper run 2, Fig. 7).
AUTHORS_DQN = {"hidden": (40, 40), "gamma": 0.9, "alpha": 0.7}
#: rl-baselines3-zoo ``hyperparams/dqn.yml``, ``CartPole-v1`` (commit ce95481), without
#: its ``n_timesteps`` (the budget is ``--steps`` here).
ZOO_CARTPOLE_DQN = {
    "learning_rate": 2.3e-3,
    "batch_size": 64,
    "buffer_size": 100_000,
    "learning_starts": 1000,
    "gamma": 0.99,
    "target_update_interval": 10,
    "train_freq": 256,
    "gradient_steps": 128,
    "exploration_fraction": 0.16,
    "exploration_final_eps": 0.04,
    "policy_kwargs": {"net_arch": [256, 256]},
}
LEARNERS = ("authors-dqn", "authors-dqn-budget", "sb3-dqn", "sb3-dqn-zoo", "sb3-ppo")
SB3 = {
    "sb3-dqn": (DQN, {}),
    "sb3-dqn-zoo": (DQN, ZOO_CARTPOLE_DQN),
    "sb3-ppo": (PPO, {}),
}


def make_env(scenario: str, iterations: int, pitch_rate: bool, normalize: bool):
    """The Gymnasium adapter on ``scenario``, capped at ``iterations``."""
    return gymnasium.make(
        replication.GYM_ID,
        scenario=scenario,
        max_iterations=iterations,
        max_episode_steps=iterations,
        pitch_rate=pitch_rate,
        normalize=normalize,
    )


def greedy_lengths(act: Callable, env, episodes: int) -> list[int]:
    """Iterations inside the limit of ``episodes`` greedy episodes; ``act(obs, env)`` is
    the action index. Episode ``k`` starts from ``reset(seed=EVAL_SEED + k)``."""
    lengths = []
    for k in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + k)
        length, done = 0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs, env))
            length += int(reward)
            done = terminated or truncated
        lengths.append(length)
    return lengths


def policy_action(policy) -> Callable:
    """``act(obs, env)`` of a policy in the controllers' call shape: it reads the adapter's
    dm_control environment, and its wheel velocity is mapped to the action index."""
    return lambda obs, env: PAPER_ACTIONS.index(policy(env.unwrapped.dm_env))


def authors_dqn(seed: int, scenario: str, iterations: int, episodes: int, steps: int, args):
    """The authors' DQN over ``episodes`` episodes and at SB3's step budget: two records."""
    sc = scenarios.get(scenario, max_iterations=iterations)
    full = train.train("dqn", sc, episodes, seed, **AUTHORS_DQN)
    prefill = full.config.prefill
    used = prefill + full.table["length"].cumsum().to_numpy()
    n = int(np.searchsorted(used, steps) + 1) if used[-1] >= steps else episodes
    short = full if n == episodes else train.train("dqn", sc, n, seed, **AUTHORS_DQN)
    same = full.table.iloc[:n].drop(columns="wall_time_s").reset_index(drop=True)
    if not same.equals(short.table.drop(columns="wall_time_s")):
        raise RuntimeError(f"seed {seed}: the {n}-episode run is not the full run's start")
    env = make_env(scenario, iterations, pitch_rate=False, normalize=False)
    out = {}
    for name, r in (("authors-dqn", full), ("authors-dqn-budget", short)):
        act = policy_action(r.policy())
        out[name] = {
            "train_steps": int(prefill + r.table["length"].sum()),
            "train_episodes": len(r.table),
            "train_full_last_100": float(r.table["truncated"].tail(100).mean()),
            "greedy_lengths": greedy_lengths(act, env, args.episodes),
        }
    return out


def sb3(name: str, seed: int, scenario: str, iterations: int, steps: int, args) -> dict:
    """One SB3 learner trained for ``steps`` environment steps, then greedy."""
    cls, kwargs = SB3[name]
    env = make_env(scenario, iterations, args.pitch_rate, normalize=True)
    model = cls("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **kwargs)
    model.learn(total_timesteps=steps)
    act = lambda obs, e: int(model.predict(obs, deterministic=True)[0])  # noqa: E731
    evaluation = make_env(scenario, iterations, args.pitch_rate, normalize=True)
    return {
        "train_steps": int(model.num_timesteps),
        "greedy_lengths": greedy_lengths(act, evaluation, args.episodes),
    }


def settings(args) -> dict:
    """What each learner is, for the JSON and the page."""
    obs = "pitch reading / bound" + (", pitch rate / bound" if args.pitch_rate else "")
    return {
        "authors-dqn": {
            "observation": "pitch reading",
            "config": {**AUTHORS_DQN, "episodes": args.dqn_episodes, "recipe": "authors"},
        },
        "authors-dqn-budget": {
            "observation": "pitch reading",
            "config": {**AUTHORS_DQN, "steps": args.steps, "recipe": "authors"},
        },
        "sb3-dqn": {"observation": obs, "config": {"defaults": "SB3"}},
        "sb3-dqn-zoo": {"observation": obs, "config": ZOO_CARTPOLE_DQN},
        "sb3-ppo": {"observation": obs, "config": {"defaults": "SB3"}},
    }


def one_seed(seed: int, args) -> list[dict]:
    """Every chosen learner on one seed: one record each."""
    torch.set_num_threads(1)
    done: dict[str, dict] = {}
    if {"authors-dqn", "authors-dqn-budget"} & set(args.learners):
        done |= authors_dqn(
            seed, args.scenario, args.iterations, args.dqn_episodes, args.steps, args
        )
    for name in args.learners:
        if name in SB3:
            done[name] = sb3(name, seed, args.scenario, args.iterations, args.steps, args)
    records = []
    for name in args.learners:
        r = {"learner": name, "seed": seed, **done[name]}
        r["full"] = sum(n == args.iterations for n in r["greedy_lengths"])
        records.append(r)
    return records


def run(args) -> list[dict]:
    """Every seed (``--jobs`` processes at a time), its records printed as they come;
    returns the records in seed order."""
    if args.jobs == 1:
        records = [r for seed in args.seeds for r in one_seed(seed, args)]
        for r in records:
            _print(args.scenario, r)
        return records
    by_seed = {}
    with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(one_seed, seed, args): seed for seed in args.seeds}
        for future in as_completed(futures):
            by_seed[futures[future]] = future.result()
            for r in by_seed[futures[future]]:
                _print(args.scenario, r)
    return [r for seed in args.seeds for r in by_seed[seed]]


def _print(scenario: str, r: dict) -> None:
    print(
        f"{scenario} {r['learner']} seed {r['seed']}: trained {r['train_steps']} steps, "
        f"greedy lengths {r['greedy_lengths']}",
        flush=True,
    )


def summary(records: Sequence[dict], iterations: int, learners: dict) -> pd.DataFrame:
    """One row per learner: observation, training steps, greedy outcomes over seeds."""
    rows = []
    for name, group in pd.DataFrame(records).groupby("learner", sort=False):
        lengths = np.concatenate(group["greedy_lengths"].to_list())
        per_seed = group["greedy_lengths"].map(lambda ls: sum(n == iterations for n in ls))
        rows.append(
            {
                "learner": name,
                "observation": learners[name]["observation"],
                "training steps (median over seeds)": int(group["train_steps"].median()),
                "training steps (range)": f"{group['train_steps'].min()}-{group['train_steps'].max()}",
                f"greedy episodes reaching {iterations}": f"{int((lengths == iterations).sum())} of {len(lengths)}",
                "full per seed": " ".join(map(str, per_seed)),
                "median greedy length": float(np.median(lengths)),
                "shortest greedy episode": int(lengths.min()),
            }
        )
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame) -> str:
    """A DataFrame as a Markdown table (one row per line)."""
    cells = [list(table.columns)] + table.astype(str).values.tolist()
    lines = ["| " + " | ".join(r) + " |" for r in cells]
    lines.insert(1, "|" + "---|" * len(table.columns))
    return "\n".join(lines) + "\n"


def write(records: list[dict], args, out: Path) -> pd.DataFrame:
    """``<scenario>.json``, ``.csv`` and ``.md`` under ``out``; returns the summary."""
    learners = settings(args)
    body = {
        "scenario": args.scenario,
        "iterations": args.iterations,
        "seeds": args.seeds,
        "steps": args.steps,
        "greedy_episodes": args.episodes,
        "eval_seed": EVAL_SEED,
        "learners": {k: v for k, v in learners.items() if k in args.learners},
        "records": records,
    }
    files.write_text(out / f"{args.scenario}.json", json.dumps(body, indent=1) + "\n")
    rows = [
        {"learner": r["learner"], "seed": r["seed"], "tilt_seed": EVAL_SEED + k, "length": n}
        for r in records
        for k, n in enumerate(r["greedy_lengths"])
    ]
    files.write_table(pd.DataFrame(rows), out / f"{args.scenario}.csv")
    table = summary(records, args.iterations, learners)
    files.write_text(out / f"{args.scenario}.md", markdown(table))
    return table


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="learnable", choices=scenarios.names())
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=LEARNERS)
    ap.add_argument("--steps", type=int, default=50_000, help="SB3's environment steps per seed")
    ap.add_argument("--dqn-episodes", type=int, default=1500, help="the authors' DQN's episodes")
    ap.add_argument("--episodes", type=int, default=5, help="greedy episodes per seed")
    ap.add_argument("--iterations", type=int, default=2000, help="iteration cap per episode")
    ap.add_argument("--pitch-rate", action="store_true", help="SB3 also observes the pitch rate")
    ap.add_argument("--jobs", type=int, default=1, help="seeds trained at once (processes)")
    ap.add_argument("--out", type=Path, default=Path("docs/peers"), help="output directory")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    records = run(args)
    print(markdown(write(records, args, args.out)), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
