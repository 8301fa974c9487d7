"""Training speed against the bare physics, measured side by side in one run.

Each learner's training is recorded once (untimed: every physics step's servo target and
each episode's start, :func:`replication.speed.record`), then per round it is timed
again beside

  (a)  the bare physics of exactly those runs: :func:`replication.speed.replay`, the
       compiled loop of ``mj_step`` calls (and in ``gazebo`` the velocity reset) with the
       recorded targets and starts, no Python per step;
  (a') the same replay as a Python loop around ``mujoco.mj_step`` (the floor's old B,
       for comparison: its interpreter overhead is not physics);

for (b) Q-learning (one run), (c) DQN with the authors' recipe (5 seeds batched), (d) DQN
with the standard options (target network, Huber, 20 updates per episode; 5 seeds
batched), and (e) Stable-Baselines3's DQN on the Gymnasium adapter (the peer). Ratios
are physics steps per second against (a): a training loop cannot beat the bare physics,
so (b), (c), (d) are at most 1. Rounds are interleaved and the median of each round's
ratio is reported (its two sides ran back to back), because the machine is shared and
noisy.

    .venv/bin/python bench/train_speed.py --scenario gazebo --episodes 1500 --rounds 3
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco

from replication import speed, train
from replication.agents import STANDARD_DQN, make_config
from replication.world import scenarios
from replication.world.state import STATE_SPEC

SEEDS = (0, 1, 2, 3, 4)


def python_replay(rec: speed.Recording) -> float:
    """(a'): seconds of a Python loop around ``mujoco.mj_step`` over the recording."""
    from replication import env

    e = env.load(rec.scenario, seed=0)
    m, d = e.physics.model.ptr, e.physics.data.ptr
    ctrl, qvel, zero = d.ctrl, d.qvel, rec.scenario.velocity_reset
    step, trace = mujoco.mj_step, rec.trace.tolist()
    t = time.perf_counter()
    for i in range(len(rec.starts)):
        mujoco.mj_setState(m, d, rec.starts[i], STATE_SPEC)
        for c in trace[rec.offsets[i] : rec.offsets[i + 1]]:
            ctrl[0] = ctrl[1] = c
            if zero:
                qvel.fill(0.0)
            step(m, d)
    return time.perf_counter() - t


def timed(runs: list[train.Run]) -> float:
    """Seconds of training the runs as one batch."""
    t = time.perf_counter()
    train.run_batch(runs)
    return time.perf_counter() - t


def sb3(scenario: str, steps: int) -> float:
    """Physics steps per second of Stable-Baselines3's DQN learning on the Gymnasium adapter
    (one physics step per iteration in every scenario but ``gazebo``, whose mean is 1.7)."""
    import gymnasium
    import torch
    from stable_baselines3 import DQN

    import replication

    torch.set_num_threads(1)
    g = gymnasium.make(replication.GYM_ID, scenario=scenario)
    model = DQN("MlpPolicy", g, learning_starts=1000, buffer_size=10_000, seed=0, verbose=0)
    e = g.unwrapped.dm_env
    before = e.physics.steps_taken()
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    return (e.physics.steps_taken() - before) / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="learnable", choices=scenarios.names())
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--sb3-steps", type=int, default=5000)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    sc = scenarios.get(a.scenario)
    dqn = {"hidden": (40, 40), "gamma": 0.9, "alpha": 0.7}  # Fig. 7's network (notebook)
    learners = {
        "q": [train.Run(make_config("qlearning", alpha=0.8), sc, a.episodes, SEEDS[0])],
        "dqn": [train.Run(make_config("dqn", **dqn), sc, a.episodes, s) for s in SEEDS],
        "dqn_std": [
            train.Run(make_config("dqn", **dqn, **STANDARD_DQN), sc, a.episodes, s) for s in SEEDS
        ],
    }
    recs = {k: speed.record(runs, 10**8) for k, runs in learners.items()}
    steps = {k: sum(r.steps for r in recs[k]) for k in learners}
    res: dict[str, list[float]] = {}
    for r in range(a.rounds):
        for k, runs in learners.items():
            res.setdefault(k, []).append(steps[k] / timed(runs))
            res.setdefault("bare_" + k, []).append(
                steps[k] / sum(speed.replay(x)[0] for x in recs[k])
            )
        res.setdefault("python_b", []).append(steps["q"] / sum(python_replay(x) for x in recs["q"]))
        res.setdefault("sb3", []).append(sb3(a.scenario, a.sb3_steps))
        print(
            f"round {r + 1}/{a.rounds}: " + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in res.items()),
            flush=True,
        )
    med = {k: statistics.median(v) for k, v in res.items()}
    print(
        f"\nscenario {a.scenario}, {a.episodes} episodes, median of {a.rounds} rounds, physics steps/s"
    )
    labels = {
        "q": "(b) Q-learning training (1 run)",
        "bare_q": "    (a) bare physics, the same steps",
        "dqn": "(c) DQN, authors' recipe, 5 seeds batched",
        "bare_dqn": "    (a) bare physics, the same steps",
        "dqn_std": "(d) DQN, standard options, 5 seeds batched",
        "bare_dqn_std": "    (a) bare physics, the same steps",
        "sb3": "(e) Stable-Baselines3 DQN (Gym)",
    }
    for k, label in labels.items():
        print(f"{label:<46}{med[k]:>14,.0f}")
    b, b_py = 1e6 / med["bare_q"], 1e6 / med["python_b"]
    print(f"\nB, compiled replay:           {b:.2f} us per physics step")
    print(f"B, Python loop around mj_step: {b_py:.2f} us per physics step (the old floor's B)")

    def ratio(num: str, den: str) -> str:
        r = [x / y for x, y in zip(res[num], res[den], strict=True)]
        return f"{statistics.median(r):.2f} (rounds {min(r):.2f}-{max(r):.2f})"

    print(f"(b)/(a) = {ratio('q', 'bare_q')}")
    print(f"(c)/(a) = {ratio('dqn', 'bare_dqn')}")
    print(f"(d)/(a) = {ratio('dqn_std', 'bare_dqn_std')}")
    print(f"(c)/(e) = {ratio('dqn', 'sb3')}")
    print(f"(d)/(e) = {ratio('dqn_std', 'sb3')}")


if __name__ == "__main__":
    main()
