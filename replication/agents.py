"""The paper's learners: tabular Q-learning (Algorithm 1) and DQN (Algorithm 2, torch).

This module is the public face of :mod:`replication.learners`. Each agent has a frozen,
typed config whose defaults are the paper's values (or, where the paper is silent, the
authors' code's), with the source in each field's docstring, and an episode method that
:func:`replication.train.train` calls. The greedy policies share the call shape of the
classical controllers (:class:`replication.rollout.Policy`)::

    >>> from replication import agents
    >>> cfg = agents.make_config("dqn", hidden=(40, 40), gamma=0.9, alpha=0.7)
"""

from replication.learners.common import (
    EPSILON_SCHEDULES,
    RANDOM_CHUNK,
    Episode,
    Exploration,
    LearnerConfig,
)
from replication.learners.dqn import (
    DQN_LOSSES,
    DQN_TARGETS,
    STANDARD_DQN,
    DQNAgent,
    DQNConfig,
    GreedyDQN,
    Replay,
    greedy_segments,
    q_values,
)
from replication.learners.networks import (
    batch_key,
    hidden_label,
    initial_parameters,
    layer_shapes,
)
from replication.learners.qlearning import (
    UPDATE_RULES,
    Discretiser,
    GreedyQTable,
    QLearningAgent,
    QLearningConfig,
)
from replication.learners.trained import load_trained as load_trained
from replication.validation import Choice as _Choice
from replication.validation import ConfigError, check_names
from replication.world.task import PAPER_ACTIONS

AGENTS = {"qlearning": QLearningConfig, "dqn": DQNConfig}


def make_config(kind: str, **fields) -> QLearningConfig | DQNConfig:
    """An agent config by kind name (``qlearning`` or ``dqn``) and field names."""
    _Choice(tuple(AGENTS)).check("kind", kind, ConfigError)
    cls = AGENTS[kind]
    check_names(fields, sorted(cls.__dataclass_fields__), ConfigError, f"{kind} field(s)")
    if isinstance(fields.get("exploration"), dict):
        names = sorted(Exploration.__dataclass_fields__)
        check_names(fields["exploration"], names, ConfigError, "exploration field(s)")
        fields["exploration"] = Exploration(**fields["exploration"])
    for name in ("actions", "hidden", "rate_edges"):
        if name in fields and isinstance(fields[name], list):
            fields[name] = tuple(fields[name])
    return cls(**fields)


__all__ = [
    "AGENTS",
    "DQN_LOSSES",
    "DQN_TARGETS",
    "EPSILON_SCHEDULES",
    "PAPER_ACTIONS",
    "RANDOM_CHUNK",
    "STANDARD_DQN",
    "UPDATE_RULES",
    "DQNAgent",
    "DQNConfig",
    "Discretiser",
    "Episode",
    "Exploration",
    "GreedyDQN",
    "GreedyQTable",
    "LearnerConfig",
    "QLearningAgent",
    "QLearningConfig",
    "Replay",
    "batch_key",
    "greedy_segments",
    "hidden_label",
    "initial_parameters",
    "layer_shapes",
    "make_config",
    "q_values",
]
