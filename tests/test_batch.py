"""Lockstep training: a run's numbers do not depend on the batch that computed it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from replication import agents, train
from replication.agents import STANDARD_DQN, DQNAgent, DQNConfig, make_config
from replication.learners import dqn, networks
from replication.world import scenarios

SC = scenarios.get("learnable", max_iterations=200)
CONFIGS = {
    "qlearning": make_config("qlearning", alpha=0.7),
    "dqn authors 40x40": make_config("dqn", hidden=(40, 40), gamma=0.9, alpha=0.7),
    "dqn standard 20x20": make_config("dqn", hidden=(20, 20), alpha=0.7, **STANDARD_DQN),
}
COLS = [c for c in train.COLUMNS if c != "wall_time_s"]


def assert_same_run(a: train.TrainResult, b: train.TrainResult) -> None:
    pd.testing.assert_frame_equal(a.table[COLS], b.table[COLS])
    assert a.table["loss"].notna().any() or a.kind == "qlearning"
    assert a.diverged_at == b.diverged_at and a.physics_steps == b.physics_steps
    assert a.state.keys() == b.state.keys()
    for k in a.state:
        x, y = a.state[k], b.state[k]
        same = torch.equal(x, y) if isinstance(x, torch.Tensor) else np.array_equal(x, y)
        assert same, k


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_seed_alone_and_inside_a_batch_of_five_is_bit_identical(name):
    cfg = CONFIGS[name]
    seeds = [7, 3, 11, 0, 5]
    batch = train.run_batch([train.Run(cfg, SC, 12, s) for s in seeds])
    for pos in (0, 3):  # first and inside: every position gives the run's own numbers
        alone = train.run(cfg, SC, 12, seeds[pos])
        assert_same_run(alone, batch[pos])
    assert not batch[0].table[COLS].equals(batch[1].table[COLS])  # the seeds do differ


def test_a_run_leaving_the_batch_early_changes_nothing_for_it_or_the_others():
    cfg = CONFIGS["dqn standard 20x20"]
    runs = [
        train.Run(cfg, SC, 4, 1),  # leaves after 4 episodes
        train.Run(cfg, SC, 12, 2),
        train.Run(cfg, SC, 12, 3, stop_after_full=1),  # may leave at its first full episode
        train.Run(cfg, SC, 9, 4),
    ]
    batch = train.run_batch(runs)
    assert [len(r.table) for r in batch][:2] == [4, 12]
    for r, got in zip(runs, batch, strict=True):
        assert_same_run(
            train.run(r.config, r.scenario, r.episodes, r.seed, False, r.stop_after_full), got
        )


def test_updates_after_every_step_are_per_run_inside_a_batch():
    # updates_per_step > 0 updates one run's rows mid-episode (a subset of the batch)
    cfg = make_config("dqn", hidden=(8, 8), prefill=100, memory=200, batch=20, updates_per_step=1)
    sc = scenarios.get("learnable", max_iterations=30)
    batch = train.run_batch([train.Run(cfg, sc, 4, s) for s in (5, 6, 7)])
    assert_same_run(train.run(cfg, sc, 4, 6), batch[1])


def test_runs_of_different_kinds_and_shapes_share_one_call():
    runs = [
        train.Run(CONFIGS["dqn authors 40x40"], SC, 5, 1),
        train.Run(CONFIGS["qlearning"], SC, 5, 1),
        train.Run(CONFIGS["dqn standard 20x20"], SC, 5, 1),
        train.Run(make_config("dqn", hidden=(40, 40), gamma=0.999, alpha=0.65), SC, 5, 2),
    ]
    got = train.run_batch(runs)
    assert [r.kind for r in got] == ["dqn", "qlearning", "dqn", "dqn"]
    for r, res in zip(runs, got, strict=True):
        assert_same_run(train.run(r.config, r.scenario, r.episodes, r.seed), res)
    assert train.group_key(runs[0].config) == train.group_key(
        runs[3].config
    )  # alpha, gamma: per run
    assert train.group_key(runs[0].config) != train.group_key(runs[2].config)


def test_batched_kernels_are_bit_identical_for_any_batch_size_and_position():
    # The measured property the identity rests on: each run's forward, gradient and loss
    # from its slice alone, for the shapes the experiments use. (Other shapes are not
    # guaranteed: on an AMD EPYC, hidden (7,) with minibatch 9 differs in the last bits,
    # up to 3.6e-15 in Q, at odd positions; see the next test.)
    gen = torch.Generator().manual_seed(0)
    for hidden, n in [((40, 40), 100), ((40, 40), 32), ((40, 40), 4), ((20, 20), 100)]:
        shapes = agents.layer_shapes(hidden, 10)
        flat = torch.stack([agents.initial_parameters(hidden, 10, gen) * 3 for _ in range(6)])
        x = torch.rand(6, n, 1, generator=gen, dtype=torch.float64) * 10 - 5
        y = torch.rand(6, n, 10, generator=gen, dtype=torch.float64)

        def step(f, xx, yy, shapes=shapes):
            layers = networks.layers(f, shapes)
            q, hs = networks.forward(layers, xx)
            loss, dq = networks.loss_and_grad("huber", q, yy)
            return q, loss, networks.backward(layers, hs, dq)

        full = step(flat, x, y)
        for i in (0, 4, 5):
            one = step(flat[i : i + 1].clone(), x[i : i + 1].clone(), y[i : i + 1].clone())
            for a, b in zip(one, full, strict=True):
                assert torch.equal(a[0], b[i]), (hidden, n, i)


def test_batched_kernels_of_other_shapes_agree_to_rounding():
    # Shapes the experiments do not use: the same numbers up to the last bits of a double.
    gen = torch.Generator().manual_seed(0)
    for hidden, n in [((7,), 9), ((6, 6), 9), ((3,), 5)]:
        shapes = agents.layer_shapes(hidden, 10)
        flat = torch.stack([agents.initial_parameters(hidden, 10, gen) * 3 for _ in range(6)])
        x = torch.rand(6, n, 1, generator=gen, dtype=torch.float64) * 10 - 5
        y = torch.rand(6, n, 10, generator=gen, dtype=torch.float64)
        full = _kernel_step(flat, x, y, shapes)
        for i in range(6):
            one = _kernel_step(flat[i : i + 1], x[i : i + 1], y[i : i + 1], shapes)
            for a, b in zip(one, full, strict=True):
                torch.testing.assert_close(a[0], b[i], rtol=1e-12, atol=1e-12)


def _kernel_step(flat, x, y, shapes):
    layers = networks.layers(flat.clone(), shapes)
    q, hs = networks.forward(layers, x.clone())
    loss, dq = networks.loss_and_grad("huber", q, y.clone())
    return q, loss, networks.backward(layers, hs, dq)


def test_batch_join_and_leave_keep_each_runs_state():
    cfg = DQNConfig(hidden=(6, 6), prefill=0)
    ags = [DQNAgent(cfg, np.random.default_rng(i), 100, 5.0) for i in range(3)]
    before = [a.state_dict() for a in ags]
    nets = dqn.join(ags)
    assert [a.row for a in ags] == [0, 1, 2] and all(a.nets is nets for a in ags)
    dqn.leave(ags, [ags[1]])
    assert ags[1].nets is not nets and len(nets) == 2 and ags[2].row == 1
    for a, b in zip(ags, before, strict=True):
        assert all(torch.equal(a.state_dict()[k], b[k]) for k in b)
    with pytest.raises(ValueError, match="share"):
        dqn.join([ags[0], DQNAgent(DQNConfig(hidden=(5,)), np.random.default_rng(0), 9, 5.0)])
