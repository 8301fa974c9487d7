"""Training speed against the bare physics, measured side by side in one run.

Prints iterations/s of
  (a) a bare ``mj_step(nstep=control_period)`` loop over the same compiled model that
      replays, per learner, the very episodes that learner's training ran (same start
      states, same servo targets), so both sides simulate the same physics,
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
from replication.agents import STANDARD_DQN


class _Recorder:
    """Wraps ``env.load`` so a training run logs each episode's start state and servo
    targets; :func:`bare` then replays exactly that physics without the learner."""

    def __init__(self):
        self.starts: list = []
        self.ctrls: list[list[float]] = []
        self.env = None

    def load(self, *args, **kwargs):
        e = _LOAD(*args, **kwargs)
        adv, reset = e.advance, e.reset_reading
        ctrl = e.physics.data.ctrl

        def advance(v):
            out = adv(v)
            self.ctrls[-1].append(float(ctrl[0]))
            return out

        def reset_reading():
            r = reset()
            self.starts.append(e.physics.get_state().copy())
            self.ctrls.append([])
            return r

        e.advance, e.reset_reading = advance, reset_reading
        self.env = e
        return e


_LOAD = env.load


def record(kind: str, scenario: str, episodes: int, **fields) -> _Recorder:
    """Runs one training with the recorder in place (not timed)."""
    rec = _Recorder()
    train.env_mod.load = rec.load
    try:
        train.train(kind, scenario=scenario, episodes=episodes, seed=0, **fields)
    finally:
        train.env_mod.load = _LOAD
    return rec


def bare(rec: _Recorder) -> float:
    """Iterations/s of mj_step alone over the recorded run: same starts, same targets."""
    e = env.load(rec.env.scenario, seed=0)
    m, d = e.physics.model.ptr, e.physics.data.ptr
    ctrl = e.physics.data.ctrl
    nstep = e.scenario.control_period
    step = mujoco.mj_step
    n = 0
    t = time.perf_counter()
    for start, targets in zip(rec.starts, rec.ctrls, strict=True):
        e.physics.set_state(start)
        for c in targets:
            ctrl[0] = ctrl[1] = c
            step(m, d, nstep)
        n += len(targets)
    return n / (time.perf_counter() - t)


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
    keys = ("q", "bare_q", "dqn", "bare_dqn", "dqn_std", "bare_dqn_std", "sb3")
    res: dict[str, list[float]] = {k: [] for k in keys}
    lengths: dict[str, float] = {}
    runs = {"q": ("qlearning", {}), "dqn": ("dqn", {}), "dqn_std": ("dqn", STANDARD_DQN)}
    recs = {k: record(kind, a.scenario, a.episodes, **f) for k, (kind, f) in runs.items()}
    for r in range(a.rounds):
        for k, (kind, f) in runs.items():
            speed, lengths[k] = trained(kind, a.scenario, a.episodes, **f)
            res[k].append(speed)
            res["bare_" + k].append(bare(recs[k]))
        res["sb3"].append(sb3(a.scenario, a.sb3_steps))
        print(
            f"round {r + 1}/{a.rounds}: " + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in res.items())
        )
    med = {k: statistics.median(v) for k, v in res.items()}
    print(f"\nscenario {a.scenario}, {a.episodes} episodes, median of {a.rounds} rounds")
    print(f"{'loop':<34}{'iterations/s':>14}{'mean ep. length':>18}")
    labels = {
        "q": "(b) Q-learning training",
        "bare_q": "    (a) bare mj_step, same physics",
        "dqn": "(c) DQN training, authors' recipe",
        "bare_dqn": "    (a) bare mj_step, same physics",
        "dqn_std": "(d) DQN training, standard options",
        "bare_dqn_std": "    (a) bare mj_step, same physics",
        "sb3": "(e) Stable-Baselines3 DQN (Gym)",
    }
    for k, label in labels.items():
        print(f"{label:<38}{med[k]:>14,.0f}{lengths.get(k, float('nan')):>18.1f}")
    print(f"\n(b)/(a) = {med['q'] / med['bare_q']:.2f}   goal >= 0.8")
    print(f"(c)/(a) = {med['dqn'] / med['bare_dqn']:.2f}   goal >= 0.5")
    print(f"(d)/(a) = {med['dqn_std'] / med['bare_dqn_std']:.2f}")
    print(f"(c)/(e) = {med['dqn'] / med['sb3']:.1f}    goal >= 20")
    print(f"(d)/(e) = {med['dqn_std'] / med['sb3']:.1f}")


if __name__ == "__main__":
    main()
