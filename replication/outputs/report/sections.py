"""The report's other sections: figures beside the paper's captions, what each mechanism
does, every paper-vs-code discrepancy, the claims in every scenario, the controllers, the
compute and provenance."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from replication import evidence, paths
from replication.analysis.measures import parting_across, run_summary
from replication.analysis.stats import APPROX, N_BOOT
from replication.outputs import provenance
from replication.outputs.report.data import PAPER_FIGURES, ReportData
from replication.outputs.report.text import bullets, heading, num, para, table
from replication.paper import discrepancies
from replication.paper.settings import ITERATIONS
from replication.world import scenarios


def figures_section(data: ReportData) -> list[str]:
    """Each of the paper's figures regenerated, embedded, with its caption beside ours."""
    have = {p.stem: p for p in data.figures}
    out = heading(2, "The paper's figures, regenerated")
    out += para(
        "The arXiv source carries the captions, not the images: each figure below is drawn from",
        "this replication's runs; the paper's caption is quoted beside ours. Every other figure",
        "(scenarios, ablations, the authors' output) is in `figures/`.",
    )
    root = paths.results()
    for number, caption, stem in PAPER_FIGURES:
        p = have.get(stem)
        if p is None:
            continue
        rel = p.relative_to(root).as_posix() if p.is_relative_to(root) else p.as_posix()
        out += [f"**{number}.** The paper: *{caption}*.", "", f"![{number}: {caption}]({rel})", ""]
    return out


def rule_section(data: ReportData) -> list[str]:
    """How a claim becomes a verdict."""
    return heading(2, "How a claim is judged") + para(
        "Each claim is a set of values of its measure (*holds if*); each seed gives one value;",
        f"the interval is a 95 % percentile bootstrap of the mean over seeds ({N_BOOT} resamples).",
        "*Reproduced* if the interval lies inside the set, *not reproduced* if wholly outside,",
        "*inconclusive* if it straddles the boundary, with too few seeds, or when the runs are",
        "shorter than the claim's horizon while some seed has not shown the event. 'Full-length':",
        "the episode reached the iteration cap; a seed *learns* when at least 90 % of its last",
        "100 episodes are full-length; 'never': an event not seen within the run. A reward the",
        f"paper states as a share of its {ITERATIONS}-iteration maximum (D1's 1750) is scaled by",
        f"cap/{ITERATIONS}; 'approximately' is ±{APPROX:.0%}. The probability that *one* run does",
        "what a claim says is in [The DQN claims as draws](#draws).",
    )


def claims_section(data: ReportData) -> list[str]:
    """Every claim in every scenario, a value per cell."""
    c = data.claims
    shown = pd.DataFrame(
        {
            "#": c["id"],
            "scenario": c["scenario"],
            "measure": c["measure"],
            "holds if": c["target"],
            "mean": c["mean"],
            "CI low": c["ci_lo"],
            "CI high": c["ci_hi"],
            "seeds": c["n_seeds"],
            "verdict": c["verdict"],
        }
    )
    return [
        *heading(2, "Claims by scenario", "claims-by-scenario"),
        table(shown),
        "",
        "Every value per seed, and the reason for each verdict: `data/07_claims.csv`.",
        "",
    ]


def ablation_section(data: ReportData) -> list[str]:
    """What each mechanism of ``gazebo`` (and each deviation of ``learnable``) does."""
    out = []
    for base, summary in data.ablations.items():
        names = "; ".join(scenarios.ABLATIONS.get(base, {})) or "none"
        out += heading(3, f"Each mechanism of `{base}` undone in turn")
        out += para(f"The mechanisms: {names} (notebook 05).")
        dev = discrepancies.deviation_evidence(summary, base)
        out += [table(dev) if len(dev) else "(no ablation runs)", ""]
    if data.timing is not None and len(data.timing):
        lo, hi = evidence.AUTHORS_RANDOM_EPISODES
        out += heading(3, "Iteration timing from random-policy lengths")
        out += para(
            "Episode lengths of a uniformly random policy (`replication.evidence.timing_table()`),",
            f"beside the random early episodes of the authors' log ({lo}-{hi} iterations):",
        )
        out += [table(discrepancies.timing_evidence(data.timing)), ""]
    return out


def discrepancy_section(data: ReportData) -> list[str]:
    """Every paper-vs-code discrepancy and the choice of each scenario."""
    return [
        *heading(2, "Paper vs code: every discrepancy, and the choice of each scenario"),
        *para(
            "Sources: the authors' code and the Gazebo and plugin sources, cited in",
            "`docs/sources.md`; scenario columns are read from `replication.world.scenarios`,",
            "agent choices from the agents' default configs.",
        ),
        table(discrepancies.discrepancy_table()),
        "",
    ]


def training_section(data: ReportData) -> list[str]:
    """The runs per configuration, alpha's effect in the authors' recipe, the controllers."""
    out = []
    if data.training is not None and len(data.training):
        out += [
            *heading(2, "Training runs per configuration"),
            table(run_summary(data.training)),
            "",
        ]
        parts = parting_across(data.training, "alpha")
        dqn = parts[parts["kind"] == "dqn"] if len(parts) else parts
        if len(dqn):
            out += para(
                "**α in the authors' DQN recipe.** Its target is Q[a] + α·(r + γ max Q′) with an L1",
                "loss fitted as Keras did (4 Adam steps on one set of targets): on the first step the",
                "gradient on Q[a] is −sign(r + γ max Q′)/N for every α, so runs that differ only in α",
                "part only where a later step of a fit moved a prediction by more than α·|r + γ max Q′|.",
                f"Seeds whose runs are identical for every α: {int(dqn['parted_at'].isna().sum())} of {len(dqn)}.",
            )
    if data.controllers is not None and len(data.controllers):
        summ = (
            data.controllers.groupby(["scenario", "controller"], sort=False)
            .agg(
                seeds=("seed", "count"),
                held_mean=("iterations_held", "mean"),
                held_min=("iterations_held", "min"),
                rms_pitch_deg=("rms_pitch_deg", "mean"),
                max_abs_command=("max_abs_command", "max"),
            )
            .reset_index()
        )
        out += [*heading(2, "Controllers (Fig. 8)"), table(summ), ""]
    return out


def provenance_section(data: ReportData) -> list[str]:
    """Compute, seeds and seeding, the ODE cross-check, and the provenance."""
    prov = dict(data.prov or {})
    if not prov:
        return []
    pkgs = prov.pop("packages", {})
    sweep = prov.pop("sweep", None)
    pipe = prov.pop("pipeline", None)
    fl = prov.pop("floor", None)
    out = heading(2, "Compute, seeds and provenance")
    out += para(
        "Seeding: one seed per run derives the task's random state (initial tilts, the Gazebo",
        "world's drawn iteration lengths and stale readings), the agent's exploration and replay",
        "sampling, and its initial weights (`replication.train.seed_everything`): the same seed",
        "gives the same run, bit for bit, alone or batched, locally or on Dask. The physics",
        "engine is cross-checked against ODE, the engine Gazebo ran, in the velocity-reset world",
        "(README, `make cross-check-ode`).",
    )
    items = [f"{k.replace('_', ' ')}: `{v}`" for k, v in prov.items()]
    if sweep:
        items.append(
            f"sweep: {sweep['runs']} runs, {num(sweep['compute_time_s'])} s of compute, "
            f"{sweep['iterations']} iterations, {num(sweep['iterations_per_s'])} iterations/s"
        )
    if pipe:
        items.append(
            "pipeline: " + ", ".join(f"{k} {v:.0f} s" for k, v in pipe.get("notebooks", {}).items())
        )
    items.append("packages: " + ", ".join(f"{k} {v}" for k, v in pkgs.items()))
    out += bullets(items)
    if fl:  # one line: the pipeline rewrites it once its wall time is known
        out[-1:-1] = [f"- {provenance.floor_line(fl)}"]
    return out + time_section(pipe or {})


#: The breakdown's columns (:mod:`replication.outputs.breakdown`), as the report names them.
TIME_PARTS = {
    "kernel_start_s": "kernel start",
    "busy_s": "sweeps, busy",
    "tail_s": "sweeps, tail",
    "figures_s": "figures",
    "recordings_s": "recordings",
    "other_cells_s": "other cells",
    "finish_s": "finish",
    "wall_s": "wall",
}


def time_section(pipe: dict) -> list[str]:
    """Where each notebook's wall time went, s, as the pipeline measured it (none without
    its breakdown)."""
    parts = pipe.get("breakdown") or {}
    if not parts:
        return []
    rows = []
    for name, b in parts.items():
        row = {"notebook": name, **{v: b.get(k, 0.0) for k, v in TIME_PARTS.items()}}
        row["sweeps, busy"] = b.get("sweeps_s", 0.0) - b.get("tail_s", 0.0)
        ex = b.get("executor", {})
        row["executor"] = f"{ex.get('kind', '?')} ×{ex.get('workers', '?')}"
        row["unaccounted"] = f"{100 * b.get('gap', 0.0):.1f} %"
        rows.append(row)
    df = pd.DataFrame(rows).round(1)
    return [
        *heading(3, "Where the wall time went"),
        *para(
            "Per notebook, measured: the kernel's start, the sweeps (busy, and the tail: from",
            "the first worker idle with no more work to the last run back), the cells' own",
            "time less their sweeps (figures, recordings, other), and papermill's finish.",
        ),
        table(df),
        "",
    ]


def figure_paths(root: Path | None = None) -> list[Path]:
    """The figures the report embeds (PNG)."""
    return sorted((root or paths.figures()).glob("*.png"))
