"""Training speed against the bare physics, measured side by side in one run.

Prints iterations/s of
  (a) a bare ``mj_step(nstep=control_period)`` loop over the same compiled model,
  (b) Q-learning training (``train.train('qlearning')``),
  (c) DQN training with the authors' recipe (``train.train('dqn')``),
  (d) DQN training with the standard options (target network, Huber, 20 updates/episode),
  (e) Stable-Baselines3's DQN on the Gymnasium adapter of the same scenario,
and the ratios (b)/(a), (c)/(a), (d)/(a), (c)/(e). Rounds are interleaved and the median
of each is reported, because the machine is shared and noisy.

    .venv/bin/python bench/train_speed.py --scenario learnable --episodes 1500 --rounds 3

Goals (issue 3): Q-learning >= 0.8 x bare physics; DQN >= 0.5 x bare; DQN >= 20 x SB3.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco

from replication import env, scenarios, train

STANDARD_DQN = dict(
    target_rule="standard", loss="huber", target_update=5, updates_per_episode=20, fit_batch=100
)


def bare(scenario: str, iterations: int, episode_length: int) -> float:
    """Iterations/s of mj_step alone, resetting to the start state every episode_length."""
    e = env.load(scenario, seed=0)
    e.reset()
    m, d = e.physics.model.ptr, e.physics.data.ptr
    start = e.physics.get_state().copy()
    nstep = e.scenario.control_period
    step = mujoco.mj_step
    n_ep = max(1, iterations // episode_length)
    t = time.perf_counter()
    for _ in range(n_ep):
        e.physics.set_state(start)
        for _ in range(episode_length):
            step(m, d, nstep)
    return n_ep * episode_length / (time.perf_counter() - t)


def trained(kind: str, scenario: str, episodes: int, **fields) -> tuple[float, float]:
    """(iterations/s, mean episode length) of one training run."""
    t = time.perf_counter()
    r = train.train(kind, scenario=scenario, episodes=episodes, seed=0, **fields)
    dt = time.perf_counter() - t
    n = int(r.table["length"].sum())
    return n / dt, n / len(r.table)


def sb3(scenario: str, steps: int) -> float:
    """Iterations/s of Stable-Baselines3's DQN learning on the Gymnasium adapter."""
    import gymnasium
    import torch
    from stable_baselines3 import DQN

    import replication  # noqa: F401  (registers the id)

    torch.set_num_threads(1)
    g = gymnasium.make(replication.GYM_ID, scenario=scenario)
    model = DQN("MlpPolicy", g, learning_starts=1000, buffer_size=10_000, seed=0, verbose=0)
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="learnable", choices=scenarios.names())
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--sb3-steps", type=int, default=5000)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    res: dict[str, list[float]] = {k: [] for k in ("bare", "q", "dqn", "dqn_std", "sb3")}
    lengths: dict[str, float] = {}
    for r in range(a.rounds):
        q, lengths["q"] = trained("qlearning", a.scenario, a.episodes)
        res["q"].append(q)
        n_iter = int(lengths["q"] * a.episodes)
        res["bare"].append(bare(a.scenario, n_iter, max(1, round(lengths["q"]))))
        d, lengths["dqn"] = trained("dqn", a.scenario, a.episodes)
        res["dqn"].append(d)
        ds, lengths["dqn_std"] = trained("dqn", a.scenario, a.episodes, **STANDARD_DQN)
        res["dqn_std"].append(ds)
        res["sb3"].append(sb3(a.scenario, a.sb3_steps))
        print(
            f"round {r + 1}/{a.rounds}: " + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in res.items())
        )
    med = {k: statistics.median(v) for k, v in res.items()}
    print(f"\nscenario {a.scenario}, {a.episodes} episodes, median of {a.rounds} rounds")
    print(f"{'loop':<34}{'iterations/s':>14}{'mean ep. length':>18}")
    labels = {
        "bare": "(a) bare mj_step",
        "q": "(b) Q-learning training",
        "dqn": "(c) DQN training, authors' recipe",
        "dqn_std": "(d) DQN training, standard options",
        "sb3": "(e) Stable-Baselines3 DQN (Gym)",
    }
    for k, label in labels.items():
        print(f"{label:<34}{med[k]:>14,.0f}{lengths.get(k, float('nan')):>18.1f}")
    print(f"\n(b)/(a) = {med['q'] / med['bare']:.2f}   goal >= 0.8")
    print(f"(c)/(a) = {med['dqn'] / med['bare']:.2f}   goal >= 0.5")
    print(f"(d)/(a) = {med['dqn_std'] / med['bare']:.2f}")
    print(f"(c)/(e) = {med['dqn'] / med['sb3']:.1f}    goal >= 20")
    print(f"(d)/(e) = {med['dqn_std'] / med['sb3']:.1f}")


if __name__ == "__main__":
    main()
