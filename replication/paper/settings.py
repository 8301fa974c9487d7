"""The paper's experimental settings, defined once (Section IV, Figs. 4-8).

Notebooks, experiments, claims and the pipeline all read these frozen records; the
notebooks' ``parameters`` cells repeat them as literals (papermill needs literals) and
``tests/test_notebooks.py`` checks that the defaults there equal the values here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from replication.agents import hidden_label

#: Training episodes per run (Section IV: 1500).
EPISODES = 1500
#: Iterations per episode at most, the maximum reward (Section IV: 2000).
ITERATIONS = 2000
#: Q-learning's "maximum possible accumulated rewards, 200" (tex line 74): perhaps the
#: Q-learning runs were capped at 200 iterations; its claims are measured at this cap too.
QLEARNING_WRITTEN_MAXIMUM = 200


@dataclass(frozen=True)
class Setting:
    """One figure's learner: an agent kind, its fixed fields and the alphas it sweeps."""

    figure: str
    """The paper's figure, e.g. ``Fig. 4``."""
    caption: str
    """The figure's title as the paper prints it."""
    stem: str
    """File stem of the regenerated figure under ``results/figures``."""
    kind: str
    """``qlearning`` or ``dqn``."""
    gamma: float
    """Discount."""
    alphas: tuple[float, ...]
    """The learning rates (Q-learning) or target blends (DQN) of the figure's curves."""
    hidden: tuple[int, ...] = ()
    """Hidden ReLU widths (DQN only)."""

    @property
    def fields(self) -> dict:
        """The fixed agent fields (everything but alpha)."""
        return {"gamma": self.gamma, **({"hidden": self.hidden} if self.kind == "dqn" else {})}

    def select(self, alpha: float) -> dict:
        """The tidy tables' column values of this setting's runs at ``alpha``."""
        hidden = hidden_label(self.hidden) if self.kind == "dqn" else ""
        return {"kind": self.kind, "hidden": hidden, "gamma": self.gamma, "alpha": alpha}

    def but(self, **changes) -> Setting:
        """A copy with fields changed (e.g. a notebook's parameters)."""
        return dataclasses.replace(self, **changes)


#: Fig. 4: tabular Q-learning, three learning rates, gamma 0.999 (Section IV-A).
FIG4_QLEARNING = Setting(
    "Fig. 4", "Rewards vs Episodes", "fig4_qlearning", "qlearning", 0.999, (0.7, 0.65, 0.8)
)
#: Fig. 6: DQN run 1 (Section IV-B), 2 x 20 ReLU, gamma 0.999, three alphas.
DQN_RUN1 = Setting(
    "Fig. 6",
    "Rewards for three different αs with γ 0.999",
    "fig6_dqn_run1",
    "dqn",
    0.999,
    (0.65, 0.7, 0.8),
    (20, 20),
)
#: Fig. 7: DQN run 2, 2 x 40 ReLU, gamma 0.9. "Both curves" are read as alpha 0.7 and
#: 0.8: the text changes the architecture right after saying that the rewards "with alpha
#: values of 0.7 and 0.8 are very low" while 0.65 already reached 2000, so the two curves
#: rerun are the two that failed; 0.7 is also the authors' notebook's value.
DQN_RUN2 = Setting(
    "Fig. 7",
    "Rewards vs Episodes for New Architecture",
    "fig7_dqn_run2",
    "dqn",
    0.9,
    (0.7, 0.8),
    (40, 40),
)
#: The trained policy shown beside the controllers in Fig. 8: DQN run 2 at alpha 0.7,
#: the configuration of the authors' notebook log.
FIG8_DQN = DQN_RUN2.but(
    figure="Fig. 8",
    caption="Performance curve for PID, Fuzzy logic and LQR",
    stem="fig8_controllers",
    alphas=(0.7,),
)
#: The training runs behind the claims (Figs. 4, 6, 7).
CLAIMED = (FIG4_QLEARNING, DQN_RUN1, DQN_RUN2)
