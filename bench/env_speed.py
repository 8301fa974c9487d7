"""Environment stepping speed against the bare physics, measured side by side in one run.

For each scenario, records one run of a P controller (v = 3 * pitch, which balances in the
``learnable`` scenarios so that episodes are long) through the environment's own physics
recording (:meth:`replication.world.state.WorldState.record_physics`), then times

  (a)  the bare physics of that run: :func:`replication.speed.replay`, the compiled loop
       of ``mj_step`` calls with each step's recorded servo target (and in ``gazebo`` the
       velocity reset), episode starts set with ``mj_setState``,
  (b1) the fast path, ``BalanceEnvironment.step`` (dm_env TimeSteps),
  (b2) the fast core, ``BalanceEnvironment.advance`` (what rollouts and the pre-fill call),
  (c)  dm_control's own ``control.Environment.step`` (``fast=False``),

each integrating the same trajectory (checked: the final ``qpos`` is the same bit for bit),
and prints the ratios (b1)/(a), (b2)/(a), (c)/(a) of physics steps per second. (b) and (c)
are one Python call per iteration into the compiled loops; (a) has no per-iteration call,
so the ratios say what an iteration's Python costs. Rounds are interleaved and the median
of each is reported, because the machine is shared and noisy.

    .venv/bin/python bench/env_speed.py --iterations 20000 --rounds 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from replication import env, speed
from replication.world import scenarios

SEED = 0
GAIN = 3.0  # the P controller, m/s per degree of pitch


def record(name: str, iterations: int) -> tuple[np.ndarray, speed.Recording]:
    """The P controller's commands over ``iterations`` iterations, and their physics."""
    e = env.load(name, seed=SEED)
    e.state.record_physics(10 * iterations * max(1, e.scenario.control_period))
    commands = np.zeros(iterations)
    r = e.reset_reading()
    for k in range(iterations):
        commands[k] = v = GAIN * r
        r, out, truncated = e.advance(v)
        if out or truncated:
            r = e.reset_reading()
    return commands, speed.Recording(e.scenario, *e.state.recorded())


def stepped(name: str, commands: np.ndarray, how: str) -> tuple[float, np.ndarray]:
    """(seconds, final qpos) of the commands through ``advance``, or ``step`` on the fast
    or dm_control path."""
    e = env.load(name, seed=SEED, fast=how != "dm_control")
    if how == "advance":
        values = commands.tolist()
        e.reset_reading()
        adv, reset = e.advance, e.reset_reading
        t = time.perf_counter()
        for v in values:
            _, out, truncated = adv(v)
            if out or truncated:
                reset()
    else:
        actions = [np.array([v]) for v in commands]
        e.reset()
        step, reset = e.step, e.reset
        t = time.perf_counter()
        for a in actions:
            if step(a).last():
                reset()
    return time.perf_counter() - t, e.physics.data.qpos.copy()


LOOPS = {
    "a": "(a)  bare physics (compiled replay)",
    "b1": "(b1) fast step (dm_env)",
    "b2": "(b2) fast advance()",
    "c": "(c)  dm_control step",
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--iterations", type=int, default=20000, help="iterations per loop per round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument(
        "--scenarios", nargs="+", default=list(scenarios.names()), choices=scenarios.names()
    )
    a = p.parse_args()
    summary = []
    for name in a.scenarios:
        commands, rec = record(name, a.iterations)
        final = rec.ends[-1]
        res: dict[str, list[float]] = {k: [] for k in LOOPS}
        for _ in range(a.rounds):
            for key in LOOPS:
                if key == "a":
                    dt, qpos = speed.replay(rec)
                else:
                    how = {"b1": "step", "b2": "advance", "c": "dm_control"}[key]
                    dt, qpos = stepped(name, commands, how)
                if not np.array_equal(qpos, final):
                    raise AssertionError(f"{name}: loop {key} integrated another trajectory")
                res[key].append(rec.steps / dt)
        med = {k: statistics.median(v) for k, v in res.items()}
        print(
            f"\n{name}: {a.iterations} iterations ({rec.steps} physics steps, {len(rec.starts)} episodes) x {a.rounds} rounds"
        )
        for key, label in LOOPS.items():
            spread = f"{min(res[key]):,.0f}-{max(res[key]):,.0f}"
            print(f"  {label:<36}{med[key]:>12,.0f} steps/s   (rounds {spread})")
        ratios = {
            k: statistics.median(x / y for x, y in zip(res[k], res["a"], strict=True))
            for k in ("b1", "b2", "c")
        }
        print("  " + "   ".join(f"({k})/(a) = {v:.2f}" for k, v in ratios.items()))
        summary.append((name, ratios))
    print("\nscenario          (b1)/(a)  (b2)/(a)  (c)/(a)")
    for name, r in summary:
        print(f"{name:<18}{r['b1']:>8.2f}  {r['b2']:>8.2f}  {r['c']:>7.2f}")


if __name__ == "__main__":
    main()
