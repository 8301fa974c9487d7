"""The Markdown report: claims with verdicts, the runs, the controllers, every
discrepancy and the evidence for each choice, figures and provenance.

:func:`build` lays out the tables the other rooms computed (``replication.paper``,
``replication.analysis``, :mod:`replication.outputs.provenance`) and states the rule;
:func:`write` saves ``results/REPORT.md``. Every number in the text comes from those
tables: none is written here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from replication import authors, evidence, files, paths
from replication.analysis.display import fmt
from replication.analysis.measures import parting_across, run_summary
from replication.analysis.stats import APPROX, MIN_SEEDS, N_BOOT, VERDICTS
from replication.outputs import provenance
from replication.paper import discrepancies, match
from replication.paper.settings import ITERATIONS
from replication.world import scenarios


def markdown_table(df: pd.DataFrame) -> str:
    """A DataFrame as a GitHub-flavoured Markdown table (``|`` in cells escaped)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        cells = [fmt(v).replace("|", "\\|").replace("\n", " ") for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _scenario_of(claims: pd.DataFrame) -> pd.Series:
    """Each claim row's scenario name (without the ``[overrides]`` of its runs)."""
    return claims["scenario"].astype(str).str.split(" [", n=1, regex=False).str[0]


def verdict_counts(claims: pd.DataFrame) -> pd.DataFrame:
    """Per scenario: how many claims are reproduced, not reproduced, inconclusive."""
    counts = pd.crosstab(_scenario_of(claims), claims["verdict"])
    counts = counts.reindex(columns=list(VERDICTS), fill_value=0)
    order = list(dict.fromkeys(_scenario_of(claims)))
    return counts.reindex(order).rename_axis("scenario").reset_index()


def claims_by_scenario(claims: pd.DataFrame) -> str:
    """One row per claim, a column block per scenario: measured mean [95 % CI], verdict."""
    scen = _scenario_of(claims)
    order = [s for s in dict.fromkeys(scen) if s]
    first = claims.drop_duplicates("id").set_index("id")
    shown = pd.DataFrame(
        {
            "#": first.index,
            "source": first["figure"].to_numpy(),
            "claim (paper)": first["claim"].to_numpy(),
            "measure": first["measure"].to_numpy(),
            "claim holds if": first["target"].to_numpy(),
        }
    )
    for sc in order:
        rows = claims[scen == sc].set_index("id")
        cells = []
        for cid in first.index:
            if cid not in rows.index:
                cells.append("—")
                continue
            r = rows.loc[cid]
            cells.append(
                f"{fmt(r['mean'])} [{fmt(r['ci_lo'])}, {fmt(r['ci_hi'])}] **{r['verdict']}**"
            )
        shown[f"`{sc}`"] = cells
    return markdown_table(shown)


def claims_markdown(claims: pd.DataFrame) -> str:
    """The claims table with every detail (per seed, reason), one row per claim and scenario."""
    shown = pd.DataFrame(
        {
            "#": claims["id"],
            "source": claims["figure"],
            "claim (paper)": claims["claim"],
            "measure": claims["measure"],
            "claim holds if": claims["target"],
            "measured: mean [95% CI]": [
                f"{fmt(m)} [{fmt(lo)}, {fmt(hi)}]"
                for m, lo, hi in zip(claims["mean"], claims["ci_lo"], claims["ci_hi"], strict=True)
            ],
            "seeds": claims["n_seeds"],
            "per seed": claims["per_seed"],
            "scenario": claims["scenario"],
            "verdict": [
                f"**{v}** ({r})" for v, r in zip(claims["verdict"], claims["reason"], strict=True)
            ],
        }
    )
    return markdown_table(shown)


def match_markdown(table: pd.DataFrame, variants: Sequence[str]) -> str:
    """The match table: one row per fingerprint, the authors' value, and per variant its
    per-seed mean [95 % CI] (range) and verdict."""
    rows = []
    for _, g in table.groupby("fingerprint", sort=False):
        g = g.set_index("variant")
        row = {"fingerprint": g["what"].iloc[0], "authors": g["authors"].iloc[0]}
        for v in variants:
            if v not in g.index:
                row[f"`{v}`"] = "—"
                continue
            r = g.loc[v]
            row[f"`{v}`"] = (
                f"{fmt(r['mean'])} [{fmt(r['ci_lo'])}, {fmt(r['ci_hi'])}] "
                f"({fmt(r['min'])}–{fmt(r['max'])}) **{r['verdict']}**"
            )
        rows.append(row)
    return markdown_table(pd.DataFrame(rows))


_MARK = {"matches": "✓", "differs": "✗", "inconclusive": "?"}


def match_grid(table: pd.DataFrame, variants: Sequence[str]) -> str:
    """Verdicts only: one row per variant, one column per fingerprint (✓ ✗ ?), and counts."""
    counts = match.match_counts(table)
    rows = []
    for v in variants:
        g = table[table["variant"] == v].set_index("fingerprint")
        row = {"variant": f"`{v}`"}
        row.update({f: _MARK[g.loc[f, "verdict"]] for f in g.index})
        row.update({k: int(counts.loc[v, k]) for k in match.MATCH_VERDICTS})
        rows.append(row)
    return markdown_table(pd.DataFrame(rows))


def _match_section(table: pd.DataFrame | None) -> list[str]:
    """The match to the authors' output: the rule, the registered scenarios in full, every
    variant's verdicts, and what the data say of ``original-code``'s timing."""
    if table is None or not len(table):
        return []
    variants = list(dict.fromkeys(table["variant"]))
    registered = [v for v in variants if v in scenarios.REGISTRY]
    counts = match.match_counts(table)
    n = len(match.FINGERPRINTS)
    out = [
        "## Match to the authors' output",
        "",
        "The authors' notebook printed the replay memory after its 1000-step random pre-fill "
        "(which never reset) and the training log of its 2×40 DQN (`replication.authors`: "
        f"{authors_source()}). Each fingerprint is measured on those and, per seed, on each "
        "scenario's own pre-fill (`evidence.simulate_prefill`) and runs of the same DQN. "
        f"**Rule:** a scenario *matches* a fingerprint if the authors' value lies within its "
        f"per-seed range widened by {match.MATCH_TOLERANCE:.0%} of the authors' value (the "
        "authors ran one seed: is it a plausible draw?), *differs* otherwise, *inconclusive* "
        f"with fewer than {match.MATCH_MIN_SEEDS} seeds. Cells: mean [95 % CI] (range over seeds).",
        "",
        "Fingerprints matched, of "
        + f"{n}: "
        + ", ".join(f"`{v}` {int(counts.loc[v, 'matches'])}" for v in registered)
        + ".",
        "",
        match_markdown(table, registered),
        "",
    ]
    ablated = [v for v in variants if v not in scenarios.REGISTRY]
    if ablated:
        out += [
            "Each mechanism of `gazebo` undone in turn (✓ matches, ✗ differs, ? inconclusive):",
            "",
            match_grid(table, [v for v in variants if v == "gazebo"] + ablated),
            "",
        ]
    if {"gazebo", "original-code"} <= set(registered):
        g = table.set_index(["fingerprint", "variant"])["verdict"]
        contra = [
            f
            for f in match.FINGERPRINTS
            if g.get((f, "gazebo")) == "matches" and g.get((f, "original-code")) == "differs"
        ]
        if contra:
            out += [
                "**`original-code` is an ablation, not the authors' world.** Its timing (1 ms "
                "iterations, no command hold) was first chosen from the random-policy episode "
                "lengths alone; the pre-fill trace contradicts it: `gazebo` matches and "
                "`original-code` differs on "
                + ", ".join(f"*{match.FINGERPRINTS[f][1]}*" for f in contra)
                + ".",
                "",
            ]
    return out


def authors_source() -> str:
    """``repository@commit, notebook`` of the authors' printed output."""
    src = authors.SOURCE
    return f"{src['repository']} @ {src['commit'][:7]}, {src['notebook']}"


def _alpha_section(training: pd.DataFrame) -> list[str]:
    """Where alpha changed nothing, and where it did: from the runs, with the reason."""
    parts = parting_across(training, "alpha")
    if not len(parts):
        return []
    dqn = parts[parts["kind"] == "dqn"]
    if not len(dqn):
        return []
    keys = ["scenario", "hidden", "gamma"]
    rows = []
    for group, g in dqn.groupby(keys, sort=False):
        parted = g[g["parted_at"].notna()]
        rows.append(
            {
                **dict(zip(keys, group, strict=True)),
                "alphas": g["alpha"].iloc[0],
                "seeds identical for every α": f"{len(g) - len(parted)}/{len(g)}",
                "parted (seed: first differing episode)": ", ".join(
                    f"{int(r.seed)}: {int(r.parted_at)}" for r in parted.itertuples()
                )
                or "—",
            }
        )
    return [
        "**α in the authors' DQN recipe.** Its target is Q[a] + α·(r + γ max Q′) and its loss "
        "the mean absolute error, fitted as Keras did: 4 Adam steps (batch 32) on one set of "
        "targets computed before the fit. On the first step the gradient on Q[a] is "
        "−sign(r + γ max Q′)/N for every α > 0, so α cancels; on the later steps it matters "
        "only where an earlier step of the same fit moved a prediction by more than "
        "α·|r + γ max Q′|, and runs that differ only in α part there. Measured, runs of the "
        "same seed:",
        "",
        markdown_table(pd.DataFrame(rows)),
        "",
    ]


def build(
    claims: pd.DataFrame,
    training: pd.DataFrame | None = None,
    controllers: pd.DataFrame | None = None,
    settings: Mapping[str, Any] | None = None,
    prov: Mapping[str, Any] | None = None,
    figures: Sequence[str | Path] = (),
    min_seeds: int = MIN_SEEDS,
    ablations: Mapping[str, pd.DataFrame] | None = None,
    timing: pd.DataFrame | None = None,
    match_table: pd.DataFrame | None = None,
) -> str:
    """The report's Markdown text.

    Args:
        claims: :func:`replication.paper.verdicts.evaluate_claims` output.
        training: the tidy training table (for the per-configuration summary).
        controllers: :func:`replication.paper.experiments.rollout_summary` output.
        settings: scenario, seeds, episodes, iterations as run.
        prov: :func:`replication.outputs.provenance.provenance` output.
        figures: figure files to link (relative to the report, if under the results root).
        min_seeds: the rule's minimum number of seeds (stated in the text).
        ablations: per ablated scenario (``gazebo``, ``learnable``), the
            :func:`replication.analysis.measures.run_summary` of its ablation runs.
        timing: :func:`replication.evidence.timing_table` output (the evidence for the
            iteration timing).
        match_table: :func:`replication.paper.match.match_table` of every variant.
    """
    settings = dict(settings or {})
    counts = claims["verdict"].value_counts().reindex(list(VERDICTS), fill_value=0)
    out = [
        "# Replication report: Rahman, Rashid & Hossain (2018), arXiv 1807.08272",
        "",
        "Q-learning and DQN for a self-balancing robot, replicated in MuJoCo/dm_control. "
        "Generated by `notebooks/07_report.py` (`make replicate`); do not edit by hand.",
        "",
        "**Settings:** "
        + ", ".join(
            f"{k} = `{fmt(v) if not isinstance(v, list) else v}`" for k, v in settings.items()
        ),
        "",
        f"**Verdicts:** {counts['reproduced']} reproduced, {counts['not reproduced']} not reproduced, "
        f"{counts['inconclusive']} inconclusive, of {len(claims)} (claim, scenario) pairs.",
        "",
        markdown_table(verdict_counts(claims)),
        "",
    ]
    out += _match_section(match_table)
    out += [
        "## Claims",
        "",
        "Each claim is a set of values of its measure (column *claim holds if*); each seed gives one "
        "value; the interval is a 95 % percentile bootstrap of the mean over seeds "
        f"({N_BOOT} resamples). **Rule:** *reproduced* if the interval lies inside the set, *not reproduced* "
        "if it lies wholly outside, *inconclusive* if it straddles the boundary, if fewer than "
        f"{min_seeds} seeds were run, or if the runs are shorter than the claim's horizon while some seed has "
        "not shown the event yet. 'Full-length' means the episode reached the iteration cap; episode numbers "
        "count from 1; 'never' is an event not seen in the run. A reward the paper states as a share of "
        f"its {ITERATIONS}-iteration maximum (D1's 1750) is scaled by cap/{ITERATIONS}; short-episode "
        f"rewards (D3, D4) are not. 'Approximately' is ±{APPROX:.0%}.",
        "",
        claims_by_scenario(claims),
        "",
        "Every value per seed, and the reason for each verdict, are in `data/07_claims.csv`.",
        "",
    ]
    if training is not None and len(training):
        out += ["## Training runs per configuration", "", markdown_table(run_summary(training)), ""]
        out += _alpha_section(training)
    if controllers is not None and len(controllers):
        by = ["scenario", "controller"] if "scenario" in controllers else ["controller"]
        summ = (
            controllers.groupby(by, sort=False)
            .agg(
                seeds=("seed", "count"),
                held_mean=("iterations_held", "mean"),
                held_min=("iterations_held", "min"),
                rms_pitch_deg=("rms_pitch_deg", "mean"),
                settling_time_s=("settling_time_s", "median"),
                max_abs_command=("max_abs_command", "max"),
            )
            .reset_index()
        )
        out += ["## Controllers (Fig. 8)", "", markdown_table(summ), ""]
    out += [
        "## Paper vs code: every discrepancy, and the choice of each scenario",
        "",
        "From `shared/reference/original-setup.md`; scenario columns are read from "
        "`replication.world.scenarios.REGISTRY`, agent choices from the agents' default configs.",
        "",
        markdown_table(discrepancies.discrepancy_table()),
        "",
    ]
    out += _evidence(ablations or {}, timing)
    if figures:
        out += ["## Figures", ""]
        root = paths.results()
        for f in figures:
            p = Path(f)
            rel = p.relative_to(root) if p.is_absolute() and p.is_relative_to(root) else p
            out.append(f"- [{p.name}]({rel.as_posix()})")
        out.append("")
    if prov:
        prov = dict(prov)
        pkgs = prov.pop("packages", {})
        sweep_info = prov.pop("sweep", None)
        pipe = prov.pop("pipeline", None)
        fl = prov.pop("floor", None)
        out += ["## Provenance", ""]
        out += [f"- {k.replace('_', ' ')}: `{v}`" for k, v in prov.items()]
        if sweep_info:
            out.append(
                f"- sweep: {sweep_info['runs']} runs, {sweep_info['compute_time_s']:.1f} s of compute, "
                f"{sweep_info['iterations']} iterations, {sweep_info['iterations_per_s']:.0f} iterations/s, "
                f"hosts {', '.join(sweep_info['hosts']) or '—'}"
            )
        if pipe:
            total = pipe.get("total_s")
            steps = ", ".join(f"{k} {v:.0f} s" for k, v in pipe.get("notebooks", {}).items())
            out.append(f"- pipeline: {steps}" + (f"; total {total:.0f} s" if total else ""))
        if fl:
            out.append(f"- {provenance.floor_line(fl)}")
        out.append("- packages: " + ", ".join(f"{k} {v}" for k, v in pkgs.items()))
        out.append("")
    return "\n".join(out)


def write(text: str, path: str | Path | None = None) -> Path:
    """Writes the report (default ``results/REPORT.md``)."""
    p = Path(path) if path is not None else paths.report()
    return files.write_text(p, text)  # a temporary name, renamed when complete


def update_floor(fl: Mapping[str, Any], path: str | Path | None = None) -> bool:
    """Rewrites the report's physics-floor line with ``fl`` (the pipeline does, once its
    total wall time is known); False if the report has no such line."""
    p = Path(path) if path is not None else paths.report()
    if not p.is_file():
        return False
    lines = p.read_text().split("\n")
    prefix = "- physics floor: "
    hit = [i for i, line in enumerate(lines) if line.startswith(prefix)]
    for i in hit:
        lines[i] = f"- {provenance.floor_line(fl)}"
    if hit:
        p.write_text("\n".join(lines))
    return bool(hit)


def _evidence(ablations: Mapping[str, pd.DataFrame], timing: pd.DataFrame | None) -> list[str]:
    """The measured effect of each mechanism of ``gazebo`` and each deviation of
    ``learnable``, and the random-policy timing, as lines."""
    out = []
    for base, summary in ablations.items():
        names = "; ".join(scenarios.ABLATIONS.get(base, {})) or "none"
        out += [
            f"**Ablation of `{base}`** (each mechanism undone in turn, notebook 05): {names}. "
            "The runs of these settings, with it and undone:",
            "",
        ]
        dev = discrepancies.deviation_evidence(summary, base)
        out += [markdown_table(dev) if len(dev) else "(no ablation runs given)", ""]
    if timing is not None and len(timing):
        lo, hi = evidence.AUTHORS_RANDOM_EPISODES
        out += [
            "**Iteration timing** (`control_period`, `command_hold`): episode lengths of a "
            "uniformly random policy, 5-95 % and median (`replication.evidence.timing_table()`), "
            f"beside the random early episodes of the authors' DQN log ({lo}-{hi} iterations):",
            "",
            markdown_table(discrepancies.timing_evidence(timing)),
            "",
        ]
    return out
