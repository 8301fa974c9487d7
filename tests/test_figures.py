"""The figures say what the data say: "k of n seeds learn" by the report's measure (and
"reach the cap at least once" as a separate count), the authors' moving average, IQM and
stratified-bootstrap intervals checked against hand-worked values, identical runs named
as such, split seeds drawn one by one, the scenario in every title and data file, the
iteration length of the scenario in Fig. 3, tick labels on every column, no caption over
a node, and a degree sign on every pitch limit."""

from __future__ import annotations

import re
import subprocess
import sys

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import PolyCollection
from scipy import stats as sps

from replication.agents import layer_shapes
from replication.analysis import curves, measures
from replication.outputs import figures
from replication.outputs.figures import curves as curve_figures
from replication.outputs.figures import diagrams, style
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
    """A sweep table in ``learnable``: ``learners`` reach the cap from ``learn_from`` on
    (70 % of episodes), the others never. With ``identical`` every alpha's runs are the
    same; otherwise each alpha's differ."""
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


def _run(full: list[bool], seed: int = 0) -> pd.DataFrame:
    """One run from its episodes' full-length flags (return = cap if full, else 10)."""
    n = len(full)
    ret = np.where(full, CAP, 10)
    return pd.DataFrame(
        {
            "seed": seed,
            "episode": np.arange(1, n + 1),
            "return": ret,
            "length": ret,
            "truncated": full,
            "max_iterations": CAP,
            "scenario": "gazebo",
            "alpha": 0.7,
        }
    )


def _last_100(n_full: int, before: int = 50) -> list[bool]:
    """``before`` failed episodes, then 100 of which the first ``n_full`` are full."""
    return [False] * before + [True] * n_full + [False] * (100 - n_full)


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


# --- "learn": the report's measure, once -------------------------------------------------
def test_learned_is_90_percent_full_in_the_last_100():
    assert measures.learned(_run(_last_100(90)))
    assert not measures.learned(_run(_last_100(89)))
    # Full episodes before the last 100 do not count.
    assert not measures.learned(_run([True] * 200 + _last_100(85, before=0)))


def test_learned_count_differs_from_the_count_that_reached_the_cap_once():
    # Seed 0: 95 % of its last 100 full; seed 1: 85 %; seed 2: one full episode, early.
    table = pd.concat(
        [
            _run(_last_100(95), seed=0),
            _run(_last_100(85), seed=1),
            _run([False, True] + [False] * 148, seed=2),
        ]
    )
    assert curves.learned_count(table) == (1, 3)
    assert curves.reached_count(table) == (3, 3)
    out = curves.seed_outcomes(table).set_index("seed")
    assert out["final_score"].tolist() == [0.95, 0.85, 0.0]
    assert out["first_full"].tolist() == [51.0, 51.0, 2.0]
    assert curve_figures.learn_text(1, 3) == "1 of 3 seeds learn"
    assert curve_figures.reach_text(3, 3, 200) == "3 of 3 reach 200 at least once"
    assert curve_figures.learn_text(1, 1) == "1 of 1 seed learns"


def test_a_run_listed_twice_counts_once():
    run = _run(_last_100(95))
    assert curves.learned_count(pd.concat([run, run])) == (1, 1)


# --- the authors' moving average ------------------------------------------------------------
def test_moving_average_is_the_authors_leading_window():
    # np.convolve(values, ones(w)/w, "valid"): the point at episode e averages e ... e+w-1.
    assert measures.moving_average([1, 2, 3, 4, 10], 2).tolist() == [1.5, 2.5, 3.5, 7.0]
    assert measures.moving_average([1, 2, 3, 4, 10], 5).tolist() == [4.0]
    assert len(measures.moving_average([1, 2, 3], 5)) == 0  # fewer values than the window
    assert measures.moving_average([1, 2], 1).tolist() == [1.0, 2.0]


def test_moving_average_reaches_counts_from_the_windows_first_episode():
    # Full (200) from episode 11 on, 10 before: the 10-episode mean first reaches the cap
    # at episode 11; the window from episode 10 holds one failed episode, (10 + 9 * 200) / 10
    # = 181 = 0.905 of the cap, so 90 % is reached at 10 and 95 % only at 11.
    run = _run([False] * 10 + [True] * 30)
    assert measures.moving_average_reaches(run, window=10, level=1.0) == (11.0, False)
    assert measures.moving_average_reaches(run, window=10, level=0.95)[0] == 11.0
    assert measures.moving_average_reaches(run, window=10, level=0.9)[0] == 10.0
    assert measures.moving_average_reaches(run.head(5), window=10) == (np.inf, True)


# --- IQM, stratified bootstrap, performance profiles (rliable) -----------------------------
def test_iqm_by_hand_and_against_scipy():
    assert curves.iqm([1, 2, 3, 4, 100]) == 3.0  # drop 1 and 100
    assert curves.iqm([1, 2, 3, 4]) == 2.5  # drop 1 and 4
    assert curves.iqm([5, 7, 9]) == 7.0  # int(0.75) = 0: nothing dropped
    assert curves.iqm([1, np.nan, 3, 100, 2]) == 2.5  # NaN is a missing run
    assert np.isnan(curves.iqm([np.nan, np.nan]))
    x = np.random.default_rng(1).random((7, 30))
    assert np.allclose(curves.iqm(x, axis=0), sps.trim_mean(x, 0.25, axis=0))


def test_iqm_interval_of_two_runs_is_the_range_of_the_resampled_means():
    # Two runs 0 and 1: resamples {0,0}, {0,1}, {1,1} with IQM 0, 0.5, 1 and probabilities
    # 1/4, 1/2, 1/4, so the 2.5 % and 97.5 % quantiles are 0 and 1.
    centre, lo, hi = curves.iqm_interval(np.array([[0.0], [1.0]]), reps=2000)
    assert (centre, lo, hi) == (0.5, 0.0, 1.0)
    assert curves.iqm_interval(np.array([[0.4]])) == (0.4, 0.4, 0.4)  # one run
    assert curves.iqm_interval(np.full((5, 1), 0.3)) == pytest.approx((0.3, 0.3, 0.3))


def test_iqm_interval_is_seeded_and_leaves_numpys_generator_alone():
    scores = np.array([[0.0], [0.1], [0.5], [0.95], [1.0]])
    np.random.seed(7)
    expected = np.random.rand()
    np.random.seed(7)
    a = curves.iqm_interval(scores, seed=3)
    assert np.random.rand() == expected  # the global state is restored
    assert curves.iqm_interval(scores, seed=3) == a
    assert a[1] <= a[0] <= a[2] and a[0] == pytest.approx((0.1 + 0.5 + 0.95) / 3)
    # Per episode: (runs, tasks, episodes) gives one interval per episode.
    centre, lo, hi = curves.iqm_interval(np.stack([scores, scores * 0], axis=2))
    assert centre.shape == lo.shape == hi.shape == (2,) and centre[1] == lo[1] == hi[1] == 0


def test_performance_profile_is_the_share_of_seeds_above_each_threshold():
    scores = np.array([[0.1], [0.5], [0.95], [1.0]])
    profile, lo, hi = curves.performance_profile(scores, taus=[0.0, 0.3, 0.9, 1.0])
    assert profile.tolist() == [1.0, 0.75, 0.5, 0.0]
    assert (lo <= profile).all() and (profile <= hi).all()


def test_curve_stats_name_the_scenario_and_one_seed_is_its_own_iqm():
    table = _table(alphas=(0.7,), n_seeds=1, episodes=30)
    summary, per_seed = curves.curve_stats(table, ["alpha"])
    assert list(summary.columns) == ["alpha", "scenario", *curves.STAT_COLUMNS]
    assert (summary["scenario"] == "learnable").all() and (
        per_seed["scenario"] == "learnable"
    ).all()
    run = table.sort_values("episode")["return"].to_numpy(dtype=float)
    assert np.array_equal(summary["iqm"], run) and np.array_equal(summary["mean"], run)
    smoothed, _ = curves.curve_stats(table, ["alpha"], moving_average=10)
    assert np.allclose(smoothed["iqm"], measures.moving_average(run, 10))
    assert smoothed["episode"].tolist() == list(range(1, 22))  # 30 - 10 + 1 windows


def test_the_same_table_gives_the_same_figure_data_whatever_numpys_global_state():
    table = _table(alphas=(0.7,), learners=(0, 1, 2), episodes=40)
    np.random.seed(1)
    fig, first, _ = figures.rewards_vs_episodes(table, moving_average=10)
    plt.close(fig)
    np.random.seed(2)
    fig, again, _ = figures.rewards_vs_episodes(table, moving_average=10)
    plt.close(fig)
    pd.testing.assert_frame_equal(first, again)
    assert (first["iqm_lo"] < first["iqm_hi"]).any()  # the intervals are not degenerate


# --- identical runs -------------------------------------------------------------------------
def test_identical_alphas_are_one_curve_labelled_identical():
    table = _table(identical=True)
    assert curves.identical_levels(table, "alpha") == [[0.65, 0.7, 0.8]]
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
    assert curves.identical_levels(table, "alpha") == [[0.65], [0.7], [0.8]]
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    legend = _legend_texts(fig)
    assert [t.split(":")[0] for t in legend if t.startswith("α")] == ["α 0.65", "α 0.7", "α 0.8"]
    assert not any("identical" in t for t in legend)
    plt.close(fig)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP)
    assert [ax.get_title().split("\n")[0] for ax in fig.axes] == ["α 0.65", "α 0.7", "α 0.8"]
    plt.close(fig)


# --- learners and non-learners --------------------------------------------------------------
def test_split_seeds_are_drawn_one_by_one_with_the_learned_count():
    # Seeds 0 and 1 are full on 70 % of episodes: they reach the cap but do not learn.
    table = _table(learners=(0, 1), identical=True)
    assert curves.learned_count(table[table["alpha"] == 0.7]) == (0, 5)
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    ax = fig.axes[0]
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]  # no band
    assert len(ax.get_lines()) >= 5  # a line per seed (and the cap)
    assert "0 of 5 seeds learn, 2 of 5 reach 200 at least once; each seed" in _legend_texts(fig)[0]
    plt.close(fig)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP)
    assert fig.axes[0].get_title().split("\n")[1:] == [
        "0 of 5 seeds learn",
        "2 of 5 reach 200 at least once",
    ]
    assert any(t.startswith("learn: ≥ 90 % of the last 100 episodes") for t in _texts(fig))
    plt.close(fig)


def test_some_seeds_learning_and_others_not_is_a_split():
    table = pd.concat([_run(_last_100(95), seed=0), _run(_last_100(0), seed=1)])
    assert curves.seeds_split(table)
    assert not curves.seeds_split(table[table["seed"] == 0])


def test_seeds_that_agree_get_an_iqm_band():
    table = _table(learners=range(5), identical=True)
    fig, summary, _ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    ax = fig.axes[0]
    band = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert band
    assert "5 of 5 reach 200 at least once; IQM, 95 % CI" in _legend_texts(fig)[0]
    line = [ln for ln in ax.get_lines() if ln.get_label().startswith("α")][0]
    first = summary[summary["alpha"] == 0.65]
    assert np.allclose(line.get_ydata(), first["iqm"])  # the line drawn is the IQM
    plt.close(fig)


def test_seeds_apart_are_drawn_one_by_one_even_if_all_reach_the_cap_once():
    # Every seed's first episode is full; seed 0 stays near the cap, the others fall to 10.
    rows = []
    for s in range(3):
        for e in range(1, 121):
            full = e == 1 or (s == 0 and e % 10)
            ret = CAP if full else 10
            rows.append({"seed": s, "episode": e, "return": ret, "truncated": bool(full)})
    table = pd.DataFrame(rows).assign(alpha=0.7, max_iterations=CAP, scenario="gazebo")
    assert curves.reached_count(table) == (3, 3)
    assert curves.learned_count(table) == (1, 3)
    assert curves.seeds_split(table)
    assert not curves.seeds_split(table[table["seed"] > 0])  # the two low seeds agree
    fig, *_ = figures.rewards_vs_episodes(table, moving_average=10, cap=CAP)
    ax = fig.axes[0]
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert "1 of 3 seeds learn, 3 of 3 reach 200 at least once; each seed" in _legend_texts(fig)[0]
    plt.close(fig)


def test_raw_panels_draw_the_median_and_each_seeds_authors_moving_average():
    table = _table(alphas=(0.7,), learners=(0, 1, 2), episodes=60)
    fig, *_ = figures.rewards_vs_episodes(table, cap=CAP, window=10)
    lines = fig.axes[0].get_lines()
    wide = table.pivot_table(index="episode", columns="seed", values="return")
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in lines]
    assert any(np.allclose(y, wide.median(axis=1)) for y in ys if len(y) == len(wide))
    for s in wide.columns:
        ma = measures.moving_average(wide[s].to_numpy(), 10)
        assert len(ma) == 51
        assert any(len(y) == len(ma) and np.allclose(y, ma) for y in ys), s
    plt.close(fig)


def test_fewer_episodes_than_the_window_say_so():
    fig, summary, _ = figures.rewards_vs_episodes(_table(episodes=5), moving_average=10)
    assert summary.empty
    assert "no point: runs shorter than the window" in _legend_texts(fig)[0]
    assert fig.axes[0].get_xlim() == (0.0, 5.0)
    plt.close(fig)


# --- the scenario in every title and data file ------------------------------------------------
def test_learning_curve_titles_name_the_figure_the_learner_and_the_scenario():
    table = _table(alphas=(0.7, 0.8), identical=False).assign(
        scenario="gazebo", hidden="40x40", gamma=0.9
    )
    for window in (None, 10):
        fig, summary, per_seed = figures.rewards_vs_episodes(
            table, title="Rewards vs Episodes", figure="Fig. 7", moving_average=window
        )
        title = style.title_texts(fig)
        assert "Fig. 7 · Rewards vs Episodes\nDQN 2×40, γ 0.9 · gazebo" in title
        assert (summary["scenario"] == "gazebo").all() and (per_seed["scenario"] == "gazebo").all()
        plt.close(fig)


def test_a_table_of_two_scenarios_is_refused_by_the_one_scenario_figure():
    table = pd.concat([_table(alphas=(0.7,)), _table(alphas=(0.7,)).assign(scenario="paper")])
    with pytest.raises(figures.FigureError, match="one scenario per figure"):
        figures.rewards_vs_episodes(table)


def test_save_refuses_a_figure_that_does_not_name_its_scenario(tmp_path):
    fig, ax = plt.subplots()
    ax.set_title("Rewards vs Episodes")
    data = pd.DataFrame({"scenario": ["gazebo"], "x": [1]})
    with pytest.raises(figures.FigureError, match="gazebo"):
        figures.save(fig, "untitled", data, directory=tmp_path)
    fig, ax = plt.subplots()
    ax.set_title("Rewards vs Episodes · gazebo")
    with pytest.raises(figures.FigureError, match="scenario"):  # a table without the column
        figures.save(fig, "no_column", pd.DataFrame({"x": [1]}), directory=tmp_path)
    assert not list(tmp_path.iterdir())  # nothing written
    fig, ax = plt.subplots()
    ax.set_title("Rewards vs Episodes · gazebo")
    out = figures.save(
        fig, "named", pd.DataFrame({"x": [1]}), directory=tmp_path, scenario="gazebo"
    )
    assert pd.read_csv(out["csv"])["scenario"].tolist() == ["gazebo"]


def test_rewards_grid_names_every_scenario_and_writes_it_in_its_data():
    a = _table(alphas=(0.7,), n_seeds=2, episodes=30).assign(learner="Q", variant="learnable")
    b = a.assign(variant="gazebo", scenario="gazebo")
    fig, summary, per_seed = figures.rewards_grid(pd.concat([a, b]), row="learner", col="variant")
    assert "learnable, gazebo" in fig.get_suptitle()
    assert set(zip(summary["variant"], summary["scenario"], strict=True)) == {
        ("learnable", "learnable"),
        ("gazebo", "gazebo"),
    }
    assert "scenario" in per_seed
    plt.close(fig)


def test_a_run_listed_under_two_scenarios_in_one_panel_is_one_curve():
    a = _table(alphas=(0.7,), n_seeds=2, episodes=30).assign(learner="Q", variant="paper")
    b = a.assign(scenario="paper")  # the same runs under a second scenario name
    fig, summary, _ = figures.rewards_grid(pd.concat([b, a]), row="learner", col="variant")
    assert summary["scenario"].unique().tolist() == ["paper"]
    assert len(summary) == 30
    plt.close(fig)


def test_final_scores_give_the_iqm_the_profile_and_each_seed():
    table = pd.concat(
        [_run(_last_100(k), seed=s) for s, k in enumerate((100, 95, 85, 0, 0))]
    ).assign(kind="qlearning", gamma=0.999)
    fig, estimates, outcomes = figures.final_scores(table, figure="Fig. 4")
    assert "Fig. 4 · Final performance\nQ-learning, γ 0.999 · gazebo" in style.title_texts(fig)
    iqm = estimates[estimates["statistic"] == "iqm"].iloc[0]
    assert iqm["value"] == pytest.approx((0.0 + 0.85 + 0.95) / 3)  # drop 0 and 1.0
    assert (iqm["learned"], iqm["reached"], iqm["n_seeds"]) == (2, 3, 5)
    profile = estimates[estimates["statistic"] == "profile"].set_index("tau")
    assert profile.loc[0.9, "value"] == pytest.approx(0.4)  # 0.95 and 1.0 of five seeds
    assert outcomes["final_score"].tolist() == [1.0, 0.95, 0.85, 0.0, 0.0]
    dots = [ln for ln in fig.axes[0].get_lines() if ln.get_marker() == "o"]
    assert len(dots) == 1 and sorted(dots[0].get_xdata()) == [0.0, 0.0, 0.85, 0.95, 1.0]
    assert "2 of 5 seeds learn" in _texts(fig)
    plt.close(fig)


def test_final_scores_grid_share_rows_across_panels():
    a = _table(alphas=(0.7,), n_seeds=3, episodes=120).assign(learner="Q", variant="v1")
    parts = [a, a.assign(variant="v2"), a.assign(learner="DQN")]  # no (DQN, v2)
    fig, estimates, _ = figures.final_scores_grid(pd.concat(parts), row="learner", col="variant")
    assert len(estimates) == 3 and set(estimates["statistic"]) == {"iqm"}
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["v1", "v2"]
    plt.close(fig)


def test_fig8_names_its_scenario_from_the_rollouts_settings():
    rollouts = pd.DataFrame(
        {"controller": "PID", "seed": 0, "time_s": [0.0, 0.01], "pitch_true_deg": 0.1, "reward": 1}
    )
    rollouts.attrs = {"scenario": "gazebo"}
    fig, data = figures.pitch_response(rollouts, limit=5.0)
    assert "gazebo" in fig.get_suptitle() and (data["scenario"] == "gazebo").all()
    plt.close(fig)
    rollouts.attrs = {}
    with pytest.raises(figures.FigureError, match="scenario"):
        figures.pitch_response(rollouts)


def test_authors_figures_name_the_scenarios_beside_the_authors():
    logs = {"authors (cell 28)": np.array([1, 5, 2000]), "gazebo, seed 0": np.array([1, 1, 30])}
    fig, data = figures.episode_logs(logs, cap=2000, scenarios={"gazebo, seed 0": "gazebo"})
    assert "the authors' output beside gazebo" in fig.get_suptitle()
    assert data.groupby("log")["scenario"].first().to_dict() == {
        "authors (cell 28)": "authors",
        "gazebo, seed 0": "gazebo",
    }
    plt.close(fig)


# --- Fig. 3: the iteration of the scenario drawn ------------------------------------------
def test_iteration_text_states_the_scenarios_iteration():
    # gazebo: 0-5 physics steps per iteration, drawn from the counts (11, 315, 510, 57, 5, 2)
    # of 900 iterations: mean (315 + 2*510 + 3*57 + 4*5 + 5*2) / 900 = 1536 / 900 = 1.71.
    gz = scenarios.get("gazebo")
    assert diagrams.iteration_text(gz) == "0–5 steps of 1 ms, drawn (mean 1.71)"
    assert diagrams.iteration_text(scenarios.get("paper")) == "1 ms (one physics step)"
    two = scenarios.get("paper", control_period=2)
    assert diagrams.iteration_text(two) == "2 physics steps of 1 ms (2 ms)"
    fig, blocks = figures.controller_block_diagram("gazebo")
    texts = " ".join(_texts(fig))
    assert "mean 1.71" in texts and "1 ms per iteration" not in texts
    assert "Fig. 3 · Controller Block Diagram · gazebo" in fig.get_suptitle()
    assert (blocks["scenario"] == "gazebo").all()
    plt.close(fig)


def test_figures_import_no_torch():
    code = "import sys; from replication.outputs import figures; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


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
    fig, _ = figures.pitch_response(
        rollouts, limit=5.0, paper_caption="Performance curve", scenario="paper"
    )
    grid = np.array(fig.axes).reshape(2, 3)
    _columns_have_tick_labels(fig, grid)
    title = fig.get_suptitle()
    assert all(n in title for n in names)
    assert "Performance curve" in title and "· paper" in title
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


def test_rewards_grid_title_clears_the_top_panels_however_tall():
    base = _table(alphas=(0.7,), n_seeds=2, episodes=20)
    parts = [base.assign(learner=f"L{i}", variant=f"v{j}") for i in range(2) for j in range(9)]
    for window in (None, 10):
        fig, *_ = figures.rewards_grid(
            pd.concat(parts), row="learner", col="variant", moving_average=window
        )
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        title = [t for t in fig.texts if t.get_text() == fig.get_suptitle()][0]
        box = title.get_window_extent(renderer)
        for ax in fig.axes:
            if ax.get_visible() and ax.get_title():
                assert not box.overlaps(ax.title.get_window_extent(renderer)), window
        plt.close(fig)


# --- Fig. 5: captions clear of the neurons --------------------------------------------------
def test_fig5_captions_overlap_no_node():
    fig, layers = figures.dqn_architecture(
        {"run 1": layer_shapes((20, 20), 10), "run 2": layer_shapes((40, 40), 10)}, "gazebo"
    )
    assert layers.groupby("network")["parameters"].sum().to_dict() == {
        "run 1": 2 * 20 + 21 * 20 + 21 * 10,  # (1 + bias) * 20, (20 + bias) * 20, ...
        "run 2": 2 * 40 + 41 * 40 + 41 * 10,
    }
    assert "trained in gazebo" in fig.get_suptitle()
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
def test_block_diagrams_give_limits_in_degrees_and_name_the_scenario(scenario):
    for draw in (figures.model_block_diagram, figures.controller_block_diagram):
        fig, blocks = draw(scenario)
        texts = _texts(fig)
        bare = [t for t in texts if BARE.search(t)]
        assert not bare, bare
        assert fig.get_suptitle().endswith(f"· {scenario}")
        assert (blocks["scenario"] == scenario).all()
        plt.close(fig)
    sc = scenarios.get(scenario)
    assert diagrams.pitch_limit_text(sc).startswith(f"±{sc.pitch_limit:.3g}°")


def test_degree_check_catches_a_bare_limit():
    assert BARE.search("limit ±5")
    assert BARE.search("|reading| ≥ 4.87 (quat_y)")
    assert not BARE.search("limit ±5°")


def test_labels_spell_degrees_with_the_sign():
    assert style.display_label("true pitch, 5 deg") == "true pitch, 5°"
    assert style.display_label("1 deg initial tilt") == "1° initial tilt"
    assert style.display_label("10 N m") == "10 N m"
