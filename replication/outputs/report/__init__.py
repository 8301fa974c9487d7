"""The Markdown report: a headline and the claims in the authors' world first, then the
evidence, the figures beside the paper's captions, the mechanisms, every discrepancy, the
claims in every scenario and the provenance.

:func:`build` lays out the tables the other rooms computed (:class:`ReportData`); every
number in the text comes from them, none is written here. :func:`write` saves
``results/REPORT.md``; :func:`update_floor` finishes its physics-floor line.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from replication import files, paths
from replication.outputs import provenance
from replication.outputs.report import evidence, headline, sections
from replication.outputs.report.data import PAPER_FIGURES, ReportData, evidence_tables
from replication.outputs.report.text import table as markdown_table

__all__ = [
    "PAPER_FIGURES",
    "ReportData",
    "build",
    "evidence_tables",
    "markdown_table",
    "update_floor",
    "write",
]

FLOOR_PREFIX = "- physics floor: "


def build(data: ReportData) -> str:
    """The report's Markdown text."""
    out = headline.build(data)
    out += evidence.build(data)
    out += sections.figures_section(data)
    out += sections.rule_section(data)
    out += sections.claims_section(data)
    out += sections.ablation_section(data)
    out += sections.discrepancy_section(data)
    out += sections.training_section(data)
    out += sections.provenance_section(data)
    return "\n".join(out).rstrip() + "\n"


def write(text: str, path: str | Path | None = None) -> Path:
    """Writes the report (default ``results/REPORT.md``), atomically."""
    return files.write_text(Path(path) if path is not None else paths.report(), text)


def update_floor(fl: Mapping[str, Any], path: str | Path | None = None) -> bool:
    """Rewrites the report's physics-floor line with ``fl`` (the pipeline does, once its
    total wall time is known); False if the report has no such line."""
    p = Path(path) if path is not None else paths.report()
    if not p.is_file():
        return False
    lines = p.read_text().split("\n")
    hit = [i for i, line in enumerate(lines) if line.startswith(FLOOR_PREFIX)]
    for i in hit:
        lines[i] = f"- {provenance.floor_line(fl)}"
    if hit:
        files.write_text(p, "\n".join(lines))
    return bool(hit)
