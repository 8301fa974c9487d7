"""The paper's claims as data: a typed table of :class:`Claim`, each a measure of a
selection of runs (or controller rollouts) and the set of values for which it holds.

The selections are read from :mod:`replication.paper.settings` (the runs of Figs. 4, 6
and 7), so a claim and the runs that measure it cannot drift apart. How a claim becomes a
verdict is :mod:`replication.paper.verdicts`; the rule is
:func:`replication.analysis.stats.verdict`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from replication.analysis.measures import MEASURES
from replication.analysis.stats import (
    Interval,
    at_least,
    at_most,
    between,
    equal_to,
    greater_than,
    less_than,
    near,
)
from replication.paper.settings import DQN_RUN1, DQN_RUN2, FIG4_QLEARNING, Setting


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, as a measure, a selection of runs and a set of values."""

    id: str
    figure: str
    text: str
    """The paper's (or the authors' notebook's) words."""
    source: str
    """``training`` (the sweep table) or ``rollouts`` (controller rollouts)."""
    select: tuple[tuple[str, Any], ...]
    """Column == value filters selecting the runs (or the controller)."""
    measure: str
    target: Interval
    args: tuple = ()
    compare: tuple[tuple[str, Any], ...] | None = None
    """A second selection: the measure is the per-seed difference (first - second)."""
    scale_with_cap: bool = False
    """The target is a reward at the paper's 2000-iteration cap (scaled by cap / 2000)."""
    horizon: int | None = None
    """Episodes the claim needs observed (a censored value in a shorter run decides nothing)."""
    cap: int | None = None
    """The runs' iteration cap; None: the replication's (the pipeline's ``iterations``).
    Q-learning's claims are measured again at 200, the maximum the paper writes for it."""
    tiebreak: tuple[str, Interval] | None = None
    """For a comparison: a second measure and its set, used when every seed ties on the
    first (e.g. both controllers hold the whole rollout)."""

    def describe_measure(self) -> str:
        """The measure in words."""
        text = MEASURES[self.measure][1].format(*self.args)
        if self.cap is not None:
            text += f", runs capped at {self.cap} iterations"
        return f"{text}, difference" if self.compare else text


def _sel(setting: Setting | None = None, alpha=None, **kw) -> tuple:
    """Column == value filters: a setting's runs at ``alpha`` (a tuple: any of them, the
    seed's runs averaged), or columns by name."""
    cols = setting.select(alpha) if setting is not None else {}
    return tuple({**cols, **kw}.items())


_Q, _D1, _D2 = FIG4_QLEARNING, DQN_RUN1, DQN_RUN2

#: PID against another controller: it holds longer, or, when both hold the whole rollout,
#: its pitch stays smaller (Fig. 8 plots the pitch response).
_PID_STEADIER = ("rms_pitch", less_than(0.0))

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "Q0",
        "Fig. 4",
        "Q-learning, α 0.7, 0.65 and 0.8: the robot couldn't reach the target rewards within "
        "the training period (tex line 74; the target taken as a full-length episode)",
        "training",
        _sel(_Q, _Q.alphas),
        "ever_full",
        equal_to(0.0),
        horizon=1500,
    ),
    Claim(
        "Q1",
        "Fig. 4",
        "Q-learning, α 0.7: reaches the maximum accumulated reward within 400 episodes",
        "training",
        _sel(_Q, 0.7),
        "first_full_episode",
        at_most(400),
        horizon=400,
    ),
    Claim(
        "Q2",
        "Fig. 4",
        "Q-learning, α 0.8: reaches the maximum accumulated reward within 400 episodes",
        "training",
        _sel(_Q, 0.8),
        "first_full_episode",
        at_most(400),
        horizon=400,
    ),
    Claim(
        "Q3",
        "Fig. 4",
        "Q-learning, α 0.65: never reaches the maximum accumulated reward",
        "training",
        _sel(_Q, 0.65),
        "ever_full",
        equal_to(0.0),
        horizon=1500,
    ),
    Claim(
        "Q4",
        "Fig. 4",
        "Q-learning: the α 0.7 curve is less stable than the α 0.8 curve",
        "training",
        _sel(_Q, 0.7),
        "instability",
        greater_than(0.0),
        compare=_sel(_Q, 0.8),
    ),
    *(
        Claim(
            f"{c_id}/200",
            "Fig. 4",
            f"{text} (the maximum written as 200: runs capped at 200 iterations)",
            "training",
            sel,
            measure,
            target,
            compare=compare,
            horizon=horizon,
            cap=200,
        )
        for c_id, text, sel, measure, target, compare, horizon in (
            (
                "Q1",
                "Q-learning, α 0.7: reaches the maximum within 400 episodes",
                _sel(_Q, 0.7),
                "first_full_episode",
                at_most(400),
                None,
                400,
            ),
            (
                "Q2",
                "Q-learning, α 0.8: reaches the maximum within 400 episodes",
                _sel(_Q, 0.8),
                "first_full_episode",
                at_most(400),
                None,
                400,
            ),
            (
                "Q3",
                "Q-learning, α 0.65: never reaches the maximum",
                _sel(_Q, 0.65),
                "ever_full",
                equal_to(0.0),
                None,
                1500,
            ),
            (
                "Q4",
                "Q-learning: the α 0.7 curve is less stable than the α 0.8 curve",
                _sel(_Q, 0.7),
                "instability",
                greater_than(0.0),
                _sel(_Q, 0.8),
                None,
            ),
        )
    ),
    Claim(
        "D0",
        "Fig. 6",
        "DQN 2×20, γ 0.999: the total rewards for α 0.65 are significantly higher than for "
        "α 0.7 and 0.8 (tex line 204)",
        "training",
        _sel(_D1, 0.65),
        "mean_return",
        greater_than(0.0),
        compare=_sel(_D1, (0.7, 0.8)),
    ),
    Claim(
        "D1",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.65: starts approximately from 1750",
        "training",
        _sel(_D1, 0.65),
        "mean_return_first",
        near(1750),
        args=(100,),
        scale_with_cap=True,
        horizon=100,
    ),
    Claim(
        "D2",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.65: reaches the maximum, 2000, within 200 episodes",
        "training",
        _sel(_D1, 0.65),
        "first_full_episode",
        at_most(200),
        horizon=200,
    ),
    Claim(
        "D2m",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.65: reaches the maximum, 2000, within 200 episodes, on the "
        "100-episode moving average the authors plotted",
        "training",
        _sel(_D1, 0.65),
        "moving_average_reaches",
        at_most(200),
        args=(100, 0.95),
        horizon=299,
    ),
    Claim(
        "D3",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.7: about 50-60 accumulated reward the whole time",
        "training",
        _sel(_D1, 0.7),
        "mean_return",
        between(50, 60),
    ),
    Claim(
        "D4",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.8: about 50-60 accumulated reward the whole time",
        "training",
        _sel(_D1, 0.8),
        "mean_return",
        between(50, 60),
    ),
    Claim(
        "D5",
        "Fig. 7",
        "DQN 2×40, γ 0.9, α 0.7: reaches the highest accumulated reward within 200 episodes",
        "training",
        _sel(_D2, 0.7),
        "first_full_episode",
        at_most(200),
        horizon=200,
    ),
    Claim(
        "D5m",
        "Fig. 7",
        "DQN 2×40, γ 0.9, α 0.7: reaches the highest accumulated reward within 200 "
        "episodes, on the 100-episode moving average the authors plotted",
        "training",
        _sel(_D2, 0.7),
        "moving_average_reaches",
        at_most(200),
        args=(100, 0.95),
        horizon=299,
    ),
    Claim(
        "D6",
        "Fig. 7",
        "DQN 2×40, γ 0.9, α 0.8: reaches the highest accumulated reward within 200 episodes",
        "training",
        _sel(_D2, 0.8),
        "first_full_episode",
        at_most(200),
        horizon=200,
    ),
    Claim(
        "D6m",
        "Fig. 7",
        "DQN 2×40, γ 0.9, α 0.8: reaches the highest accumulated reward within 200 "
        "episodes, on the 100-episode moving average the authors plotted",
        "training",
        _sel(_D2, 0.8),
        "moving_average_reaches",
        at_most(200),
        args=(100, 0.95),
        horizon=299,
    ),
    Claim(
        "N1",
        "notebook log",
        "DQN 2×40, γ 0.9, α 0.7: first full 2000-step episode at 31 (within a factor 2)",
        "training",
        _sel(_D2, 0.7),
        "first_full_episode",
        Interval(15.5, 62.0),
        horizon=62,
    ),
    Claim(
        "N2",
        "notebook log",
        "DQN 2×40, γ 0.9, α 0.7: nearly every episode full from about 45 on (>= 90 %)",
        "training",
        _sel(_D2, 0.7),
        "full_fraction_from",
        at_least(0.9),
        args=(45,),
        horizon=46,
    ),
    Claim(
        "C1",
        "Fig. 8",
        "LQR less stable than PID (authors' gains): PID holds longer (on a tie, its pitch "
        "is smaller: lower RMS)",
        "rollouts",
        _sel(controller="PID"),
        "iterations_held",
        greater_than(0.0),
        compare=_sel(controller="LQR (authors)"),
        tiebreak=_PID_STEADIER,
    ),
    Claim(
        "C2",
        "Fig. 8",
        "Fuzzy less stable than PID (authors' gains): PID holds longer (on a tie, its pitch "
        "is smaller: lower RMS)",
        "rollouts",
        _sel(controller="PID"),
        "iterations_held",
        greater_than(0.0),
        compare=_sel(controller="fuzzy P"),
        tiebreak=_PID_STEADIER,
    ),
    Claim(
        "C3",
        "Fig. 7",
        "DQN (2×40, γ 0.9, α 0.7) is stable after some episodes: >= 90 % full in the last 100",
        "training",
        _sel(_D2, 0.7),
        "full_fraction_last",
        at_least(0.9),
        args=(100,),
        horizon=100,
    ),
)
