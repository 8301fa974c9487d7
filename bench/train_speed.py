"""Training speed against the bare physics, measured side by side in one run.

Prints iterations/s of
  (a) a bare ``mj_step(nstep=control_period)`` loop over the same compiled model that
      replays, per learner, the very episodes that learner's training ran (same start
      states, same servo targets, every run of a batch), so both sides simulate the
      same physics,
  (b) Q-learning training (one run, ``train.run``), with the C episode loops
      (:mod:`replication.kernel`) and, beside it, (b') with the Python loops,
  (c) DQN training with the authors' recipe, 5 seeds batched (``train.run_batch``),
  (d) DQN training with the standard options (target network, Huber, 20 updates per
      episode), 5 seeds batched,
  (e) Stable-Baselines3's DQN on the Gymnasium adapter of the same scenario (the peer),
and the ratios (b)/(a), (b')/(a), (c)/(a), (d)/(a), (c)/(e), (d)/(e). (c) and (d) run the C
loops too where they apply (no per-step updates). Rounds are interleaved and
the median of each is reported, because the machine is shared and noisy.

    .venv/bin/python bench/train_speed.py --scenario learnable --episodes 1500 --rounds 3

Goals (issue 9): Q-learning >= 0.8 x bare; DQN with the standard options, batched over
5 seeds, >= 0.3 x bare; the authors' recipe >= 0.5 x bare where its episodes are long
(``original-code``); DQN >= 20 x SB3.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from replication import env, kernel, train
from replication.world import scenarios
from replication.agents import STANDARD_DQN, make_config

SEEDS = (0, 1, 2, 3, 4)
#: An episode's recorded start: all the next step depends on (the solver's warm start
#: too), so that the bare replay is the training's physics bit for bit.
STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class _Recorder:
    """Wraps ``env.load`` so that every environment a training makes logs each of its
    episodes' start state and servo targets; :func:`bare` replays exactly that physics."""

    def __init__(self):
        self.episodes: list[tuple] = []  # (start state, servo targets) of every episode
        self.scenario = None

    @property
    def iterations(self) -> int:
        """Iterations of every recorded episode."""
        return sum(len(targets) for _, targets in self.episodes)

    def load(self, *args, **kwargs):
        e = _LOAD(*args, **kwargs)
        self.scenario = e.scenario
        adv, reset = e.advance, e.reset_reading
        ctrl = e.physics.data.ctrl
        current: list[list[float]] = []

        def advance(v):
            out = adv(v)
            current[-1].append(float(ctrl[0]))
            return out

        def reset_reading():
            r = reset()
            current.append([])
            state = np.empty(mujoco.mj_stateSize(e.physics.model.ptr, STATE))
            mujoco.mj_getState(e.physics.model.ptr, e.physics.data.ptr, state, STATE)
            self.episodes.append((state, current[-1]))
            return r

        e.advance, e.reset_reading = advance, reset_reading
        return e


_LOAD = env.load


def _runs(cfg, scenario, episodes: int, seeds) -> list[train.Run]:
    return [train.Run(cfg, scenario, episodes, s) for s in seeds]


def record(runs: list[train.Run]) -> _Recorder:
    """Trains the runs once with the recorder in place (not timed)."""
    rec = _Recorder()
    train.env_mod.load = rec.load
    try:
        train.run_batch(runs)
    finally:
        train.env_mod.load = _LOAD
    return rec


def bare(rec: _Recorder) -> float:
    """Iterations/s of mj_step alone over the recorded runs: same starts, same targets."""
    e = env.load(rec.scenario, seed=0)
    m, d = e.physics.model.ptr, e.physics.data.ptr
    ctrl = e.physics.data.ctrl
    nstep = rec.scenario.control_period
    step = mujoco.mj_step
    n = 0
    t = time.perf_counter()
    for start, targets in rec.episodes:
        mujoco.mj_setState(m, d, start, STATE)
        for c in targets:
            ctrl[0] = ctrl[1] = c
            step(m, d, nstep)
        n += len(targets)
    return n / (time.perf_counter() - t)


def trained(runs: list[train.Run], rec: _Recorder) -> tuple[float, float]:
    """(iterations/s, mean episode length) of training the runs as one batch; the
    iterations are the recorder's (every iteration the runs simulate, the DQN's
    pre-fill included), so both sides of a ratio count the same physics."""
    t = time.perf_counter()
    results = train.run_batch(runs)
    dt = time.perf_counter() - t
    n = sum(int(r.table["length"].sum()) for r in results)
    return rec.iterations / dt, n / sum(len(r.table) for r in results)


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
    sc = scenarios.get(a.scenario)
    dqn = {"hidden": (40, 40), "gamma": 0.9, "alpha": 0.7}  # Fig. 7's network (notebook)
    learners = {
        "q": _runs(make_config("qlearning", alpha=0.8), sc, a.episodes, SEEDS[:1]),
        "dqn": _runs(make_config("dqn", **dqn), sc, a.episodes, SEEDS),
        "dqn_std": _runs(make_config("dqn", **dqn, **STANDARD_DQN), sc, a.episodes, SEEDS),
    }
    keys = ("q", "q_py", "bare_q", "dqn", "bare_dqn", "dqn_std", "bare_dqn_std", "sb3")
    res: dict[str, list[float]] = {k: [] for k in keys}
    lengths: dict[str, float] = {}
    recs = {k: record(runs) for k, runs in learners.items()}
    for r in range(a.rounds):
        for k, runs in learners.items():
            speed, lengths[k] = trained(runs, recs[k])
            res[k].append(speed)
            res["bare_" + k].append(bare(recs[k]))
            if k == "q":
                with kernel.disabled():
                    res["q_py"].append(trained(runs, recs[k])[0])
        res["sb3"].append(sb3(a.scenario, a.sb3_steps))
        print(
            f"round {r + 1}/{a.rounds}: " + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in res.items()),
            flush=True,
        )
    med = {k: statistics.median(v) for k, v in res.items()}
    print(f"\nscenario {a.scenario}, {a.episodes} episodes, median of {a.rounds} rounds")
    print(f"{'loop':<46}{'iterations/s':>14}{'mean ep. length':>18}")
    labels = {
        "q": "(b) Q-learning training (1 run)",
        "q_py": "(b') the same, Python loops",
        "bare_q": "    (a) bare mj_step, same physics",
        "dqn": "(c) DQN, authors' recipe, 5 seeds batched",
        "bare_dqn": "    (a) bare mj_step, same physics",
        "dqn_std": "(d) DQN, standard options, 5 seeds batched",
        "bare_dqn_std": "    (a) bare mj_step, same physics",
        "sb3": "(e) Stable-Baselines3 DQN (Gym)",
    }
    for k, label in labels.items():
        print(f"{label:<46}{med[k]:>14,.0f}{lengths.get(k, float('nan')):>18.1f}")

    # Each ratio: the median over rounds of that round's ratio (its two sides ran back
    # to back), with the rounds' range.
    def ratio(num: str, den: str) -> str:
        r = [x / y for x, y in zip(res[num], res[den], strict=True)]
        return f"{statistics.median(r):.2f} (rounds {min(r):.2f}-{max(r):.2f})"

    loops = "on" if kernel.get() else "off (no C compiler: (b) ran the Python loops too)"
    print(f"\nC episode loops: {loops}")
    print(f"(b)/(a) = {ratio('q', 'bare_q')}   goal >= 0.8")
    print(f"(b')/(a) = {ratio('q_py', 'bare_q')}   (the Python loops)")
    print(f"(c)/(a) = {ratio('dqn', 'bare_dqn')}   goal >= 0.5 where episodes are long")
    print(f"(d)/(a) = {ratio('dqn_std', 'bare_dqn_std')}   goal >= 0.3")
    print(f"(c)/(e) = {ratio('dqn', 'sb3')}   goal >= 20")
    print(f"(d)/(e) = {ratio('dqn_std', 'sb3')}   goal >= 20")


if __name__ == "__main__":
    main()
