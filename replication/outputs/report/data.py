"""What the report is built from: the tables the notebooks wrote, gathered once."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from replication import paths

#: The paper's figure captions (the arXiv source has the captions, not the images), and
#: the figure stem that regenerates each.
PAPER_FIGURES: tuple[tuple[str, str, str], ...] = (
    ("Fig. 1", "Simple Block Diagram of the Model", "fig1_model_block_diagram"),
    ("Fig. 2", "Gazebo Model", "fig2_mujoco_model"),
    ("Fig. 3", "Controller Block Diagram", "fig3_controller_block_diagram"),
    ("Fig. 4", "Rewards for different α", "fig4_qlearning"),
    ("Fig. 5", "Sample Deep Q Network Architecture", "fig5_dqn_architecture"),
    ("Fig. 6", "Rewards for three different αs with γ 0.999", "fig6_dqn_run1"),
    ("Fig. 7", "Rewards vs Episodes for New Architecture", "fig7_dqn_run2"),
    ("Fig. 8", "Performance curve for PID, Fuzzy logic and LQR", "fig8_controllers"),
)


@dataclass
class ReportData:
    """Everything the report states, as tables (None where a notebook did not run)."""

    claims: pd.DataFrame
    """:func:`replication.paper.verdicts.evaluate_claims` rows, every claim scenario."""
    settings: dict[str, Any]
    """scenario (the primary), seeds, episodes, iterations, quick (a smoke test)."""
    match: pd.DataFrame | None = None
    """:func:`replication.paper.match.match_table` (notebook 06)."""
    headline: dict[str, Any] | None = None
    """:func:`replication.paper.match.headline` of the primary scenario."""
    joint: pd.DataFrame | None = None
    """:func:`replication.paper.match.joint_log_match`."""
    rates: pd.DataFrame | None = None
    """:func:`replication.paper.draws.draw_rates`."""
    posterior: pd.DataFrame | None = None
    """The inference's posterior summary (notebook 08)."""
    predictive: pd.DataFrame | None = None
    """The inference's posterior-predictive percentiles (notebook 08)."""
    ablations: dict[str, pd.DataFrame] = field(default_factory=dict)
    """Per ablated scenario, :func:`replication.analysis.measures.run_summary` of its runs."""
    timing: pd.DataFrame | None = None
    controllers: pd.DataFrame | None = None
    training: pd.DataFrame | None = None
    prov: dict[str, Any] | None = None
    figures: list[Path] = field(default_factory=list)


def _csv(name: str) -> pd.DataFrame | None:
    p = paths.data() / name
    return pd.read_csv(p) if p.is_file() else None


def evidence_tables() -> dict[str, Any]:
    """The evidence notebooks 06 and 08 wrote (None where missing)."""
    h = paths.data() / "06_match_headline.json"
    return {
        "match": _csv("06_match.csv"),
        "headline": json.loads(h.read_text()) if h.is_file() else None,
        "joint": _csv("06_joint_log.csv"),
        "rates": _csv("06_draw_rates.csv"),
        "posterior": _csv("08_posterior_summary.csv"),
        "predictive": _csv("08_predictive.csv"),
    }
