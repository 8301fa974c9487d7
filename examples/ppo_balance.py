"""Stable-Baselines3 PPO on the Gymnasium adapter, trained to balance for 2000 iterations.

    .venv/bin/python examples/ppo_balance.py                      # 50k steps, seeds 0 1 2
    .venv/bin/python examples/ppo_balance.py --seeds 0 --steps 20000

For each seed: PPO with SB3's defaults (``MlpPolicy``, 2048 steps per update) learns on
``replication/BalanceRobot-v0`` in its default scenario ``learnable``, observing the
pitch and the pitch rate, normalised to [-1, 1], and choosing among the paper's ten wheel
velocities; then it runs ``--episodes`` greedy (deterministic) episodes of at most
``--iterations`` iterations on fresh initial tilts. Prints one line per seed (the greedy
episode lengths) and, with ``--json``, writes them. The README states what the full run
measured; ``tests/test_examples.py`` runs a tiny version.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium
import torch
from stable_baselines3 import PPO

import replication

#: The greedy episodes' seeds start here (training resets draw their own tilts).
EVAL_SEED = 10_000


def make_env(scenario: str = "learnable", iterations: int = 2000, **kwargs) -> gymnasium.Env:
    """The adapter as the example uses it: pitch and pitch rate, normalised (``kwargs``
    override; any adapter option or scenario field)."""
    kwargs = {"pitch_rate": True, "normalize": True, **kwargs}
    return gymnasium.make(
        replication.GYM_ID, scenario=scenario, max_iterations=iterations, **kwargs
    )


def greedy_lengths(model: PPO, env: gymnasium.Env, episodes: int, seed: int) -> list[int]:
    """Lengths (iterations inside the limit) of ``episodes`` deterministic episodes."""
    lengths = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        length, done = 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            length += int(reward)
            done = terminated or truncated
        lengths.append(length)
    return lengths


def run(
    seed: int,
    steps: int = 50_000,
    episodes: int = 5,
    iterations: int = 2000,
    scenario: str = "learnable",
    pitch_rate: bool = True,
    normalize: bool = True,
    **ppo_kwargs,
) -> dict:
    """Trains one PPO learner and evaluates it greedily; returns the seed's record.

    ``ppo_kwargs`` go to :class:`stable_baselines3.PPO` (default: SB3's defaults)."""
    torch.set_num_threads(1)
    obs = {"pitch_rate": pitch_rate, "normalize": normalize}
    env = make_env(scenario, iterations, **obs)
    model = PPO("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **ppo_kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    train_seconds = time.perf_counter() - t0
    lengths = greedy_lengths(model, make_env(scenario, iterations, **obs), episodes, EVAL_SEED)
    return {
        "seed": seed,
        "steps": steps,
        "scenario": scenario,
        **obs,
        "iterations": iterations,
        "greedy_lengths": lengths,
        "full_length": sum(n == iterations for n in lengths),
        "train_seconds": round(train_seconds, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=50_000, help="PPO training steps per seed")
    ap.add_argument("--episodes", type=int, default=5, help="greedy episodes per seed")
    ap.add_argument("--iterations", type=int, default=2000, help="iteration cap per episode")
    ap.add_argument("--scenario", default="learnable")
    ap.add_argument("--no-rate", action="store_true", help="observe the pitch only")
    ap.add_argument("--raw", action="store_true", help="observations not normalised")
    ap.add_argument("--n-steps", type=int, default=2048, help="PPO steps per update")
    ap.add_argument("--json", type=Path, help="write the per-seed records here")
    args = ap.parse_args(argv)
    records = []
    for seed in args.seeds:
        r = run(
            seed,
            args.steps,
            args.episodes,
            args.iterations,
            args.scenario,
            pitch_rate=not args.no_rate,
            normalize=not args.raw,
            n_steps=args.n_steps,
            batch_size=min(64, args.n_steps),
        )
        records.append(r)
        print(
            f"seed {seed}: greedy episode lengths {r['greedy_lengths']} "
            f"({r['full_length']} of {args.episodes} reach {args.iterations}; "
            f"trained {r['steps']} steps in {r['train_seconds']} s)",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps(records, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
