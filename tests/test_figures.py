"""The figures say what the data say: the count of seeds reaching the cap, identical runs
named as such, split seeds drawn one by one, tick labels on every column, no caption over a
node, and a degree sign on every pitch limit."""

from __future__ import annotations

import re

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import PolyCollection

from replication import figures
from replication.agents import DQNConfig
from replication.world import scenarios

CAP = 200


def _table(
    alphas=(0.65, 0.7, 0.8),
    learners=(0, 1),
    n_seeds=5,
    episodes=150,
    identical=True,
    learn_from=20,
) -> pd.DataFrame:
    """A sweep table: ``learners`` reach the cap from ``learn_from`` on, the others never.
    With ``identical`` every alpha's runs are the same; otherwise each alpha's differ."""
    rows = []
    for a in alphas:
        for s in range(n_seeds):
            rng = np.random.default_rng(s if identical else (s, int(a * 100)))
            for e in range(1, episodes + 1):
                full = s in learners and e >= learn_from and rng.random() < 0.7
                ret = CAP if full else int(rng.integers(3, 15))
                rows.append(
                    {
                        "kind": "dqn",
                        "hidden": "20x20",
                        "gamma": 0.999,
                        "alpha": a,
                        "scenario": "learnable",
                        "overrides": "",
                        "max_iterations": CAP,
                        "seed": s,
                        "episode": e,
                        "return": ret,
                        "length": ret,
                        "truncated": full,
                    }
                )
    return pd.DataFrame(rows)


def _texts(fig: plt.Figure) -> list[str]:
    """Every string drawn in a figure: titles, labels, annotations, legends, tick labels."""
    fig.canvas.draw()
    return [t.get_text() for t in fig.findobj(plt.Text) if t.get_visible() and t.get_text()]


def _legend_texts(fig: plt.Figure) -> list[str]:
    out = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return out


# --- k of n seeds ---------------------------------------------------------------------------
def test_reach_count_from_a_hand_made_table():
    table = pd.DataFrame(
        {
            "seed": [0, 0, 0, 1, 1, 1, 2, 2, 2],
            "episode": [1, 2, 3] * 3,
            "return": [5, 9, 200, 4, 6, 8, 200, 3, 200],
            "truncated": [False, False, True, False, False, False, True, False, True],
            "max_iterations": 200,
        }
    )
    assert figures.reach_count(table) == (2, 3)
    reached = figures.seeds_reaching_cap(table).set_index("seed")
    assert reached["reached"].tolist() == [True, False, True]
    assert reached["first_full"].tolist() == [3.0, np.inf, 1.0]
    # Without the truncated column a return at the cap counts.
    assert figures.reach_count(table.drop(columns="truncated"), cap=200) == (2, 3)
    assert figures.reach_count(table.drop(columns="truncated"), cap=201) == (0, 3)


def test_reach_text():
    assert figures.reach_text(2, 5, 2000) == "2 of 5 seeds reach 2000"
    assert figures.reach_text(1, 1, 200) == "1 of 1 seed reaches 200"


# --- identical runs -------------------------------------------------------------------------
def test_identical_alphas_are_one_curve_labelled_identical():
    table = _table(identical=True)
    assert figures.identical_levels(table, "alpha") == [[0.65, 0.7, 0.8]]
    fig, summary, _ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    legend = _legend_texts(fig)
    assert len(legend) == 1
    assert legend[0].startswith("α 0.65 = 0.7 = 0.8, identical runs")
    assert set(summary["alpha"]) == {0.65, 0.7, 0.8}  # the data keep every alpha
    plt.close(fig)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP)  # as run: one panel
    assert len(fig.axes) == 1
    assert fig.axes[0].get_title().startswith("α 0.65 = 0.7 = 0.8, identical runs")
    plt.close(fig)


def test_distinct_alphas_are_separate_curves():
    table = _table(identical=False)
    assert figures.identical_levels(table, "alpha") == [[0.65], [0.7], [0.8]]
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    legend = _legend_texts(fig)
    assert [t.split(":")[0] for t in legend if t.startswith("α")] == ["α 0.65", "α 0.7", "α 0.8"]
    assert not any("identical" in t for t in legend)
    plt.close(fig)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP)
    assert [ax.get_title().split("\n")[0] for ax in fig.axes] == ["α 0.65", "α 0.7", "α 0.8"]
    plt.close(fig)


# --- learners and non-learners --------------------------------------------------------------
def test_split_seeds_are_drawn_one_by_one_with_their_count():
    table = _table(learners=(0, 1), identical=True)
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    ax = fig.axes[0]
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]  # no band
    assert len(ax.get_lines()) >= 5  # a line per seed (and the cap)
    assert "2 of 5 seeds reach 200" in _legend_texts(fig)[0]
    plt.close(fig)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP)
    assert "2 of 5 seeds reach 200" in fig.axes[0].get_title()
    plt.close(fig)


def test_seeds_that_agree_get_a_mean_band():
    table = _table(learners=range(5), identical=True)
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    ax = fig.axes[0]
    assert [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert "5 of 5 seeds reach 200" in _legend_texts(fig)[0]
    plt.close(fig)


def test_seeds_apart_are_drawn_one_by_one_even_if_all_reach_the_cap_once():
    # Every seed's first episode is full; seed 0 stays near the cap, the others fall to 10.
    rows = []
    for s in range(3):
        for e in range(1, 121):
            full = e == 1 or (s == 0 and e % 10)
            ret = CAP if full else 10
            rows.append({"seed": s, "episode": e, "return": ret, "truncated": bool(full)})
    table = pd.DataFrame(rows).assign(alpha=0.7, max_iterations=CAP)
    assert figures.reach_count(table) == (3, 3)
    assert figures.seeds_split(table)
    assert not figures.seeds_split(table[table["seed"] > 0])  # the two low seeds agree
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    ax = fig.axes[0]
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert "3 of 3 seeds reach 200, each seed" in _legend_texts(fig)[0]
    plt.close(fig)


def test_raw_panels_draw_the_median_and_each_seeds_moving_average():
    table = _table(alphas=(0.7,), learners=(0, 1, 2), episodes=60)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP, window=10)
    lines = fig.axes[0].get_lines()
    wide = table.pivot_table(index="episode", columns="seed", values="return")
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in lines]
    assert any(np.allclose(y, wide.median(axis=1)) for y in ys if len(y) == len(wide))
    for s in wide.columns:
        ma = wide[s].rolling(10, min_periods=1).mean().to_numpy()
        assert any(len(y) == len(ma) and np.allclose(y, ma) for y in ys), s
    plt.close(fig)


# --- tick labels on every column ------------------------------------------------------------
def _columns_have_tick_labels(fig: plt.Figure, axes: np.ndarray) -> None:
    fig.canvas.draw()
    nrow, ncol = axes.shape
    for j in range(ncol):
        shown = [axes[i][j] for i in range(nrow) if axes[i][j].get_visible()]
        labels = [t.get_text() for t in shown[-1].get_xticklabels() if t.get_visible()]
        assert any(labels), f"column {j} has no x tick labels"
        assert shown[-1].get_xlabel(), f"column {j} has no x label"


def test_fig8_every_column_has_tick_labels_and_the_title_names_every_controller():
    names = ["PID", "fuzzy P", "LQR (authors)", "LQR (model)", "DQN 40x40"]
    t = np.arange(50) * 0.01
    rollouts = pd.concat(
        pd.DataFrame(
            {
                "controller": n,
                "seed": s,
                "time_s": t,
                "pitch_true_deg": np.sin(t * (k + 1)),
                "reward": 1,
            }
        )
        for k, n in enumerate(names)
        for s in range(2)
    )
    fig, _ = figures.pitch_response(rollouts, limit=5.0, paper_caption="Performance curve")
    grid = np.array(fig.axes).reshape(2, 3)
    _columns_have_tick_labels(fig, grid)
    title = fig._suptitle.get_text()
    assert all(n in title for n in names)
    assert "Performance curve" in title
    plt.close(fig)


def test_rewards_grid_every_column_has_tick_labels_when_a_panel_is_empty():
    a = _table(alphas=(0.7,), n_seeds=2, episodes=30).assign(learner="Q", variant="v1")
    b = a.assign(variant="v2")
    c = a.assign(learner="DQN", variant="v1")  # no (DQN, v2) panel
    fig, *_ = figures.rewards_grid(pd.concat([a, b, c]), row="learner", col="variant")
    grid = np.array([ax for ax in fig.axes if ax.get_subplotspec() is not None]).reshape(2, 2)
    assert not grid[1][1].get_visible()
    _columns_have_tick_labels(fig, grid)
    plt.close(fig)


def test_rewards_grid_with_many_columns_grows_down_not_wide():
    base = _table(alphas=(0.7,), n_seeds=2, episodes=20)
    parts = [base.assign(learner=f"L{i}", variant=f"v{j}") for i in range(2) for j in range(9)]
    fig, summary, _ = figures.rewards_grid(pd.concat(parts), row="learner", col="variant")
    panels = [ax for ax in fig.axes if ax.get_subplotspec() is not None]
    shape = panels[0].get_subplotspec().get_gridspec().get_geometry()
    assert shape == (9, 2)  # 9 variants as rows, 2 learners as columns
    assert panels[1].get_title().startswith("L1")  # a column is a learner
    assert len(summary.groupby(["variant", "learner"])) == 18
    plt.close(fig)
    few = pd.concat(parts[:3])  # 3 columns: as asked
    fig, *_ = figures.rewards_grid(few, row="learner", col="variant")
    grid = [ax for ax in fig.axes if ax.get_subplotspec() is not None]
    assert grid[0].get_subplotspec().get_gridspec().get_geometry() == (1, 3)
    plt.close(fig)


# --- Fig. 5: captions clear of the neurons --------------------------------------------------
def test_fig5_captions_overlap_no_node():
    fig, _ = figures.dqn_architecture(
        {"run 1": DQNConfig(hidden=(20, 20)), "run 2": DQNConfig(hidden=(40, 40))}
    )
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        nodes = [p.get_window_extent(renderer) for p in ax.patches]
        captions = [t for t in ax.texts if "\n" in t.get_text()]  # the layer captions
        assert len(captions) == 4
        for text in captions:
            box = text.get_window_extent(renderer)
            hit = [n for n in nodes if box.overlaps(n)]
            assert not hit, f"{text.get_text()!r} overlaps a node"
        actions = [t.get_window_extent(renderer) for t in ax.texts if "\n" not in t.get_text()]
        assert len(actions) == 10  # the output labels, one per action
        for a, b in zip(actions[:-1], actions[1:], strict=True):
            assert not a.overlaps(b), "output labels overlap"
    plt.close(fig)


# --- degrees --------------------------------------------------------------------------------
#: A "±" or a limit followed by a number with no degree sign after it.
BARE = re.compile(r"(±|≥)\s*\d+(\.\d+)?(?![\d.°])")


@pytest.mark.parametrize("scenario", ["paper", "gazebo"])
def test_block_diagrams_give_limits_in_degrees(scenario):
    for draw in (figures.model_block_diagram, figures.controller_block_diagram):
        fig, _ = draw(scenario)
        texts = _texts(fig)
        bare = [t for t in texts if BARE.search(t)]
        assert not bare, bare
        plt.close(fig)
    sc = scenarios.get(scenario)
    assert figures.pitch_limit_text(sc).startswith(f"±{sc.pitch_limit:.3g}°")


def test_degree_check_catches_a_bare_limit():
    assert BARE.search("limit ±5")
    assert BARE.search("|reading| ≥ 4.87 (quat_y)")
    assert not BARE.search("limit ±5°")


def test_labels_spell_degrees_with_the_sign():
    assert figures.display_label("true pitch, 5 deg") == "true pitch, 5°"
    assert figures.display_label("1 deg initial tilt") == "1° initial tilt"
    assert figures.display_label("10 N m") == "10 N m"


def test_rewards_grid_title_clears_the_top_panels_however_tall():
    base = _table(alphas=(0.7,), n_seeds=2, episodes=20)
    parts = [base.assign(learner=f"L{i}", variant=f"v{j}") for i in range(2) for j in range(9)]
    for window in (None, 10):
        fig, *_ = figures.rewards_grid(
            pd.concat(parts), row="learner", col="variant", moving_average=window
        )
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        title = fig._suptitle.get_window_extent(renderer)
        for ax in fig.axes:
            if ax.get_visible() and ax.get_title():
                assert not title.overlaps(ax.title.get_window_extent(renderer)), window
        plt.close(fig)
