"""Learning, not just running: the paper's learners reach full-length episodes.

In ``learnable``, within the paper's 1500 episodes, for a majority of 5 seeds:
tabular Q-learning at each of the paper's alphas (Watkins' rule, the authors' epsilon
schedule), and DQN at the paper's widths. The DQN check uses the standard options
(``agents.STANDARD_DQN``: target network, Huber loss, 20 updates per episode): the
authors' recipe reaches full episodes for a minority of seeds only (the report gives the
count; ``test_authors_dqn_recipe_does_not_learn`` pins one failing seed). Runs stop at their first full episode to keep the suite short; whole runs are
behind the ``slow`` marker (``make test-slow``).
"""

import pytest

from replication import train
from replication.agents import STANDARD_DQN
from replication.analysis import measures


def full_episode_reached(kind: str, seed: int, **fields) -> bool:
    r = train.train(
        kind, scenario="learnable", episodes=1500, seed=seed, stop_after_full=1, **fields
    )
    return bool(measures.full_episodes(r.table).any())


@pytest.mark.parametrize("alpha", [0.8, 0.7])
def test_qlearning_reaches_full_episodes_for_most_seeds(alpha):
    hits = [full_episode_reached("qlearning", s, alpha=alpha) for s in range(5)]
    assert sum(hits) >= 3, hits


@pytest.mark.parametrize("hidden, gamma", [((20, 20), 0.999), ((40, 40), 0.9)])
def test_dqn_reaches_full_episodes_for_most_seeds(hidden, gamma):
    hits = [
        full_episode_reached("dqn", s, hidden=hidden, gamma=gamma, alpha=0.7, **STANDARD_DQN)
        for s in range(5)
    ]
    assert sum(hits) >= 3, hits


def test_authors_dqn_recipe_does_not_learn():
    """Seed 0: the greedy policy collapses to one action and episodes stay ~10 long."""
    r = train.train(
        "dqn", scenario="learnable", episodes=1500, seed=0, hidden=(40, 40), gamma=0.9, alpha=0.7
    )
    assert r.table["length"].max() < 2000
    assert r.table["return"].tail(100).mean() < 50


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.8, 0.7, 0.65])
def test_qlearning_full_runs_keep_balancing(alpha):
    """Whole 1500-episode runs: the last 100 episodes average over half the cap."""
    means = [
        measures.mean_return_last(
            train.train("qlearning", "learnable", 1500, seed=s, alpha=alpha).table
        )[0]
        for s in range(5)
    ]
    assert sorted(means)[2] > 1000, means
