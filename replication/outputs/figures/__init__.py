"""The paper's figures, drawn from tidy tables (never from a simulation), one module per
kind; the functions the notebooks call are importable from here
(``from replication.outputs import figures``; ``figures.rewards_vs_episodes(...)``).

* :mod:`.style` -- the house style, titles, :func:`save` and :func:`show` (every figure
  names its scenario in its title and in its data);
* :mod:`.curves` -- Figs. 4, 6, 7 :func:`rewards_vs_episodes` and :func:`rewards_grid`;
* :mod:`.aggregates` -- final performance beside them: IQM with stratified-bootstrap
  intervals and performance profiles (:func:`final_scores`, :func:`final_scores_grid`);
* :mod:`.diagrams` -- Fig. 1 :func:`model_block_diagram`, Fig. 3
  :func:`controller_block_diagram`, Fig. 5 :func:`dqn_architecture`;
* :mod:`.robot` -- Fig. 2 :func:`robot_render`;
* :mod:`.responses` -- Fig. 8 :func:`pitch_response`;
* :mod:`.authors` -- the authors' pre-fill walk and episode log beside a scenario's;
* :mod:`.evidence` -- the log's fingerprints per seed and variant beside the authors';
* :mod:`.inference` -- the world's unknowns inferred: :func:`posterior_pairs` and
  :func:`predictive_panels`.

The statistics are :mod:`replication.analysis.curves`'.
"""

from replication.outputs.figures.aggregates import final_scores, final_scores_grid
from replication.outputs.figures.authors import episode_logs, prefill_traces
from replication.outputs.figures.curves import rewards_grid, rewards_vs_episodes
from replication.outputs.figures.diagrams import (
    controller_block_diagram,
    dqn_architecture,
    model_block_diagram,
)
from replication.outputs.figures.evidence import log_fingerprints_by_variant
from replication.outputs.figures.inference import posterior_pairs, predictive_panels
from replication.outputs.figures.responses import pitch_response
from replication.outputs.figures.robot import robot_render
from replication.outputs.figures.style import FigureError, save, show

__all__ = [
    "FigureError",
    "controller_block_diagram",
    "dqn_architecture",
    "episode_logs",
    "final_scores",
    "final_scores_grid",
    "log_fingerprints_by_variant",
    "model_block_diagram",
    "pitch_response",
    "posterior_pairs",
    "predictive_panels",
    "prefill_traces",
    "rewards_grid",
    "rewards_vs_episodes",
    "robot_render",
    "save",
    "show",
]
