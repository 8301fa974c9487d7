"""Environment stepping speed against the bare physics, measured side by side in one run.

For each scenario, prints iterations/s of
  (a)  a bare ``mj_step(m, d, nstep=control_period)`` loop over the same compiled model
       (in a stepwise scenario such as ``gazebo``: per physics step, the servo target the
       world set for that step, ``qvel[:] = 0`` if the scenario resets velocities, and one
       ``mj_step``: the same physics, none of the bookkeeping),
  (b1) the fast path, ``BalanceEnvironment.step`` with ``fast=True`` (dm_env TimeSteps),
  (b2) the fast core, ``BalanceEnvironment.advance`` (what the training loops call),
  (c)  dm_control's own ``control.Environment.step`` (``fast=False``),
and the ratios (b1)/(a), (b2)/(a), (c)/(a).

All loops replay one recorded run (a P controller, v = 3 * pitch, which balances in the
``learnable`` scenarios so that episodes are long), so they integrate the same trajectory
and reset at the same iterations: (b) and (c) by ``reset()`` when an episode ends, (a) by
the bare equivalent (``mj_resetData``, the episode's start state, ``mj_forward``). (a)
replays the servo targets the environment actually set, so the command hold costs it
nothing. Rounds are interleaved (a, b1, b2, c, a, ...) and the median of each is reported,
because the machine is shared and noisy.

    .venv/bin/python bench/env_speed.py --iterations 20000 --rounds 5

Goal (issue "balance-robot world"): (b)/(a) >= 0.8; for ``gazebo`` (issue "the authors'
Gazebo world"): (b2)/(a) >= 0.8 against the bare per-step loop.
"""

from __future__ import annotations

import argparse
import statistics
import time
import types

import mujoco
import numpy as np

from replication import env
from replication.world import gazebo, scenarios

SEED = 0
GAIN = 3.0  # the P controller, m/s per degree of pitch


def record(name: str, iterations: int):
    """One run of the P controller: (commands, servo targets, episode ends, start states).

    In a stepwise scenario the targets are per physics step (a list per iteration), caught
    by wrapping the world's ``mj_step`` for the recording only.
    """
    e = env.load(name, seed=SEED)
    d = e.physics.data
    stepwise = e.world is not None
    caught: list[float] = []
    if stepwise:

        def catching_step(m, data):
            caught.append(float(data.ctrl[0]))
            mujoco.mj_step(m, data)

        gazebo.mujoco = types.SimpleNamespace(mj_step=catching_step)
    commands = np.zeros(iterations)
    targets: list = [0.0] * iterations
    ends = np.zeros(iterations, dtype=bool)
    try:
        r = e.reset_reading()
        starts = [(d.qpos.copy(), d.qvel.copy())]
        for k in range(iterations):
            v = GAIN * r
            commands[k] = v
            caught.clear()
            r, out, truncated = e.advance(v)
            targets[k] = list(caught) if stepwise else float(d.ctrl[0])
            if out or truncated:
                ends[k] = True
                r = e.reset_reading()
                starts.append((d.qpos.copy(), d.qvel.copy()))
    finally:
        gazebo.mujoco = mujoco
    return commands, targets, ends, starts, d.qpos.copy()


def bare_stepwise(name, targets, ends, starts):
    """The bare loop of a stepwise scenario: per step, the target, the reset, one mj_step."""
    e = env.load(name, seed=SEED)
    e.reset()
    m, d = e.physics.model.ptr, e.physics.data.ptr
    zero = e.scenario.velocity_reset
    step, reset, forward = mujoco.mj_step, mujoco.mj_resetData, mujoco.mj_forward
    ctrl, qpos, qvel = d.ctrl, d.qpos, d.qvel
    fill = qvel.fill
    qpos[:], qvel[:] = starts[0]
    forward(m, d)
    episode = 0
    t = time.perf_counter()
    for k in range(len(targets)):
        for target in targets[k]:
            ctrl[0] = ctrl[1] = target
            if zero:
                fill(0.0)
            step(m, d)
        if ends[k]:
            episode += 1
            reset(m, d)
            qpos[:], qvel[:] = starts[episode]
            forward(m, d)
    dt = time.perf_counter() - t
    return len(targets) / dt, d.qpos.copy()


def bare(name, targets, ends, starts):
    e = env.load(name, seed=SEED)
    e.reset()
    m, d = e.physics.model.ptr, e.physics.data.ptr
    nstep = e.scenario.control_period
    step, reset, forward = mujoco.mj_step, mujoco.mj_resetData, mujoco.mj_forward
    ctrl, qpos, qvel = d.ctrl, d.qpos, d.qvel
    qpos[:], qvel[:] = starts[0]
    forward(m, d)
    episode = 0
    t = time.perf_counter()
    for k in range(len(targets)):
        ctrl[0] = ctrl[1] = targets[k]
        step(m, d, nstep)
        if ends[k]:
            episode += 1
            reset(m, d)
            qpos[:], qvel[:] = starts[episode]
            forward(m, d)
    dt = time.perf_counter() - t
    return len(targets) / dt, d.qpos.copy()


def dm_step(name, commands, fast: bool):
    e = env.load(name, seed=SEED, fast=fast)
    actions = [np.array([v]) for v in commands]
    e.reset()
    step, reset = e.step, e.reset
    t = time.perf_counter()
    for a in actions:
        if step(a).last():
            reset()
    dt = time.perf_counter() - t
    return len(actions) / dt, e.physics.data.qpos.copy()


def advance(name, commands):
    e = env.load(name, seed=SEED)
    values = commands.tolist()
    e.reset_reading()
    adv, reset = e.advance, e.reset_reading
    t = time.perf_counter()
    for v in values:
        _, out, truncated = adv(v)
        if out or truncated:
            reset()
    dt = time.perf_counter() - t
    return len(values) / dt, e.physics.data.qpos.copy()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--iterations", type=int, default=20000, help="iterations per loop per round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument(
        "--scenarios", nargs="+", default=list(scenarios.names()), choices=scenarios.names()
    )
    a = p.parse_args()

    loops = {
        "a": "(a)  bare mj_step",
        "b1": "(b1) fast step (dm_env)",
        "b2": "(b2) fast advance()",
        "c": "(c)  dm_control step",
    }
    summary = []
    for name in a.scenarios:
        commands, targets, ends, starts, final = record(name, a.iterations)
        res: dict[str, list[float]] = {k: [] for k in loops}
        for _ in range(a.rounds):
            for key in loops:
                if key == "a":
                    loop = bare_stepwise if scenarios.get(name).stepwise else bare
                    rate, qpos = loop(name, targets, ends, starts)
                elif key == "b1":
                    rate, qpos = dm_step(name, commands, fast=True)
                elif key == "b2":
                    rate, qpos = advance(name, commands)
                else:
                    rate, qpos = dm_step(name, commands, fast=False)
                if not np.array_equal(qpos, final):
                    raise AssertionError(f"{name}: loop {key} integrated another trajectory")
                res[key].append(rate)
        med = {k: statistics.median(v) for k, v in res.items()}
        sc = scenarios.get(name)
        n_ep = int(ends.sum())
        print(
            f"\n{name}: {a.iterations} iterations x {a.rounds} rounds, control_period "
            f"{sc.control_period}, {n_ep} episode ends (mean length {a.iterations / max(n_ep, 1):.0f})"
        )
        for key, label in loops.items():
            spread = f"{min(res[key]):,.0f}-{max(res[key]):,.0f}"
            print(f"  {label:<26}{med[key]:>10,.0f} it/s   (rounds {spread})")
        ratios = {k: med[k] / med["a"] for k in ("b1", "b2", "c")}
        print(
            f"  (b1)/(a) = {ratios['b1']:.2f}   (b2)/(a) = {ratios['b2']:.2f}   "
            f"(c)/(a) = {ratios['c']:.2f}   goal (b)/(a) >= 0.8"
        )
        summary.append((name, ratios))
    print("\nscenario          (b1)/(a)  (b2)/(a)  (c)/(a)")
    for name, r in summary:
        print(f"{name:<18}{r['b1']:>8.2f}  {r['b2']:>8.2f}  {r['c']:>7.2f}")


if __name__ == "__main__":
    main()
