"""The report's evidence sections: the match to the authors' output fingerprint by
fingerprint, the log as a whole, the claims as draws, the world's unknowns inferred."""

from __future__ import annotations

import pandas as pd

from replication import authors
from replication.outputs.report.data import ReportData
from replication.outputs.report.text import bullets, heading, interval, num, para, share, table
from replication.paper import match
from replication.world import scenarios

_MARK = {"matches": "✓", "differs": "✗", "inconclusive": "?"}


def authors_source() -> str:
    """``repository @ commit, notebook`` of the authors' printed output."""
    src = authors.SOURCE
    return f"{src['repository']} @ {src['commit'][:7]}, {src['notebook']}"


def _primary(m: pd.DataFrame, variant: str) -> pd.DataFrame:
    rows = m[m["variant"] == variant]
    return pd.DataFrame(
        {
            "fingerprint": rows["what"],
            "recipe": rows["recipe"],
            "sample": rows["sample"],
            "authors": rows["authors"],
            "seeds": rows["seeds"],
            "median": rows["median"],
            "central 95 %: low": rows["lo"],
            "central 95 %: high": rows["hi"],
            "authors' percentile": rows["percentile"],
            "verdict": rows["verdict"],
            "failed by": rows["failed_by"],
        }
    )


def _grid(m: pd.DataFrame, recipe: str) -> pd.DataFrame:
    rows = []
    sub = m[m["recipe"].isin(["", recipe])]
    for variant, g in sub.groupby("variant", sort=False):
        g = g.set_index("fingerprint")
        row = {"variant": f"`{variant}`"}
        row.update({f: _MARK[g.loc[f, "verdict"]] for f in match.FINGERPRINTS if f in g.index})
        row["✓"] = int((g["verdict"] == "matches").sum())
        row["✗"] = int((g["verdict"] == "differs").sum())
        rows.append(row)
    return pd.DataFrame(rows)


def match_section(data: ReportData) -> list[str]:
    """The match, fingerprint by fingerprint, and the verdict grid of every variant."""
    m, variant = data.match, data.settings["scenario"]
    if m is None or not len(m):
        return []
    m = m.assign(recipe=m["recipe"].fillna(""), failed_by=m["failed_by"].fillna(""))
    out = heading(2, "The authors' output as evidence", "evidence")
    out += para(
        f"The authors' notebook printed two records of its world ({authors_source()}): the",
        "replay memory after its 1000-step random pre-fill, which by a scaling bug never reset,",
        "and the training log of its 2×40 DQN. Each fingerprint is measured on those and, per",
        "seed, on each variant's own pre-fill and its runs of both DQN recipes (the notebook's",
        "2×40 and Fig. 6's 2×20). **Rule:** the authors' value *matches* when it lies within",
        f"the central 95 % of the variant's per-seed values (at least {match.MIN_SEEDS} seeds; no",
        "widening: for 30 seeds the range of the seeds, trimmed as seeds are added); a value not",
        "seen within a run (no full episode) is censored, above every number. *In-sample*: a",
        "field of the variant was set from that statistic; the headline counts the others.",
        "*Failed by*: the registered scenarios that differ (a fingerprint no other scenario",
        "fails does not discriminate).",
    )
    out += [f"**`{variant}`:**", "", table(_primary(m, variant)), ""]
    out += [
        "**Every variant** (✓ matches, ✗ differs, ? fewer seeds; the log: the 2×40 recipe):",
        "",
    ]
    out += [table(_grid(m, "2x40")), ""]
    return out


def _rate_table(
    frame: pd.DataFrame, columns: dict[str, str], count: tuple[str, str]
) -> pd.DataFrame:
    """A table of shares of seeds per variant: ``columns`` (shown name: column), then
    ``count`` (shown name, column of the count) as "k of n", the rate and its Wilson interval."""
    shown, counted = count
    return pd.DataFrame(
        {
            "variant": frame["variant"],
            **{name: frame[col] for name, col in columns.items()},
            shown: [share(k, n) for k, n in zip(frame[counted], frame["seeds"], strict=True)],
            "probability": frame["rate"],
            "Wilson low": frame["wilson_lo"],
            "Wilson high": frame["wilson_hi"],
        }
    )


def joint_section(data: ReportData) -> list[str]:
    """How often a seed's whole early log is like the authors', per recipe and world."""
    j = data.joint
    if j is None or not len(j):
        return []
    windows = "; ".join(
        f"{match.FINGERPRINTS[k].what}: {kind} {num(w)}"
        for k, (kind, w) in match.LOG_WINDOWS.items()
        if k in match.EARLY_LOG
    )
    out = heading(3, "The log as a whole")
    out += para(
        "A seed's log is *like the authors'* when every early fingerprint at once is within its",
        f"window of the authors' value ({windows}; factor: within that factor either way).",
        "The share of such seeds, with its Wilson 95 % interval, is the probability of a log like",
        "theirs in that world.",
    )
    shown = _rate_table(j, {"recipe": "recipe"}, ("like the authors'", "like"))
    return [*out, table(shown), ""]


def rates_section(data: ReportData) -> list[str]:
    """The DQN claims as draws: the share of seeds satisfying each, per variant."""
    r = data.rates
    if r is None or not len(r):
        return []
    out = heading(3, "The DQN claims as draws", "draws")
    out += para(
        "The paper trained once. For each claim on one DQN recipe, the share of seeds whose run",
        "satisfies it (Wilson 95 %): the probability that one run of the authors' recipe in that",
        "world does what the paper says. Early claims from 200-episode runs of every variant;",
        "full-length ones from 1500-episode runs of the primary scenario only (see `episodes`).",
    )
    shown = _rate_table(r, {"#": "id", "episodes": "episodes"}, ("satisfy", "satisfy"))
    return [*out, table(shown), ""]


def _torque_sentence(p: pd.DataFrame) -> str:
    """Whether the torque's interval contains the plugin's default (nothing fitted to it)."""
    rows = p[p["parameter"] == "torque"]
    if not len(rows):
        return "The posterior has no torque."
    t = rows.iloc[0]
    inside = t["ci_lo"] <= scenarios.PLUGIN_DEFAULT_TORQUE <= t["ci_hi"]
    return (
        f"The torque's 95 % interval, {interval(t['ci_lo'], t['ci_hi'])} N·m, "
        f"{'contains' if inside else 'does not contain'} "
        f"{num(scenarios.PLUGIN_DEFAULT_TORQUE)} N·m, the diff-drive plugin's default, which "
        "nothing was fitted to."
    )


def _held_out(q: pd.DataFrame) -> list[str]:
    """Each held-out statistic: the authors' value, its percentile among the posterior
    predictions, and reproduced (inside their central 95 %) or not."""
    held = q[q["kind"] == "held-out"]
    inside = (held["lo"] <= held["authors"]) & (held["authors"] <= held["hi"])
    items = [
        f"`{r.statistic}` ({r.what}): the authors' {num(r.authors)} lies at percentile "
        f"{r.percentile:.0f} of {int(r.draws)} predictions (95 % of them in "
        f"{interval(r.lo, r.hi)}): **{'reproduced' if ok else 'not reproduced'}**."
        for r, ok in zip(held.itertuples(index=False), inside, strict=True)
    ]
    out = para(
        f"**Held out, predicted, never fitted**: {share(int(inside.sum()), len(held))} of the",
        "authors' held-out statistics lie inside the central 95 % of the posterior predictions",
        "(reproduced); a percentile near 0 or 100 means the inferred world does not predict it.",
    )
    return out + bullets(items)


def inference_section(data: ReportData) -> list[str]:
    """The world's unknowns, inferred from the in-sample statistics (notebook 08)."""
    p, q = data.posterior, data.predictive
    out = heading(3, "The world's unknowns, inferred", "inference")
    if p is None or not len(p):
        return out + para(
            "Notebook 08 (the inference) wrote no posterior (`data/08_posterior_summary.csv` is",
            "absent): the world's unknowns are not inferred in this run, and no held-out",
            "statistic is predicted.",
        )
    out += para(
        "ABC-SMC (pyabc) fits the unknowns of the authors' world to the in-sample statistics",
        "only; the held-out statistics are then predicted from the posterior (notebook 08,",
        "`replication.paper.inference`). Each unknown's posterior median and 95 % interval,",
        "within its uniform prior:",
    )
    shown = pd.DataFrame(
        {
            "unknown": p["parameter"],
            "unit": p["unit"].fillna(""),
            "median": p["median"],
            "95 % interval": [
                interval(lo, hi) for lo, hi in zip(p["ci_lo"], p["ci_hi"], strict=True)
            ],
            "prior": [
                interval(lo, hi) for lo, hi in zip(p["prior_lo"], p["prior_hi"], strict=True)
            ],
            "registered gazebo": p["registered"],
        }
    )
    out += [table(shown), ""] + para(_torque_sentence(p))
    if q is None or not len(q):
        return out + para("Notebook 08 wrote no posterior predictive (`data/08_predictive.csv`).")
    return out + _held_out(q)


def build(data: ReportData) -> list[str]:
    """Every evidence section, in order."""
    return match_section(data) + joint_section(data) + rates_section(data) + inference_section(data)
