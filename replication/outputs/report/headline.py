"""The report's first screen: what holds in the authors' world and what does not, and one
row per claim in the primary scenario. Every number is read from the tables."""

from __future__ import annotations

import pandas as pd

from replication.outputs.report.data import ReportData
from replication.outputs.report.text import bullets, heading, interval, num, para, share, table
from replication.paper import match


def _ids(claims: pd.DataFrame, verdict: str, prefix: str) -> list[str]:
    rows = claims[(claims["verdict"] == verdict) & claims["id"].str.startswith(prefix)]
    return list(rows["id"])


def _words(ids: list[str]) -> str:
    return ", ".join(ids) if ids else "none"


def _rate(data: ReportData, variant: str, claim_id: str) -> str:
    """``k/n [lo %, hi %]``: how often one run satisfies the claim, or ``—``."""
    r = data.rates
    if r is None:
        return "—"
    rows = r[(r["variant"] == variant) & (r["id"] == claim_id)]
    if not len(rows):
        return "—"
    x = rows.iloc[-1]  # the longest runs last
    return f"{share(x['satisfy'], x['seeds'])} {interval(x['wilson_lo'], x['wilson_hi'], True)}"


def world_sentence(data: ReportData) -> list[str]:
    """The match to the authors' output, in one paragraph."""
    h = data.headline
    if not h:
        return []
    differs = ", ".join(match.FINGERPRINTS[f].what for f in h["differs"]) or "none"
    return para(
        f"**The world.** `{h['variant']}` is the world the authors' experiments ran in, rebuilt",
        "from their code (docs/sources.md). Of the fingerprints of their printed output that no",
        f"field of it was set from, {h['matched']} of {h['out_of_sample']} lie within the central",
        f"95 % of the world's seeds ({h['matched_discriminating']} of them fail in another",
        f"registered scenario, so they tell worlds apart); it differs on: {differs}.",
        f"Fitted to the authors' data and not counted: {', '.join(h['in_sample'])}.",
    )


def log_sentence(data: ReportData, variant: str) -> list[str]:
    """The authors' DQN log as a draw, in one paragraph."""
    j = data.joint
    if j is None or not len(j):
        return []
    own = j[(j["variant"] == variant) & (j["recipe"] == "2x40")]
    if not len(own):
        return []
    x = own.iloc[0]
    best = j[(j["recipe"] == "2x40") & j["variant"].str.startswith(f"{variant}, network")]
    extra = ""
    if len(best):
        b = best.sort_values("rate").iloc[-1]
        extra = (
            f" With the network's iterations longer (`{b['variant']}`), "
            f"{share(b['like'], b['seeds'])} {interval(b['wilson_lo'], b['wilson_hi'], True)}."
        )
    return para(
        "**The authors' DQN log** (their 2×40 recipe, one run): a seed's first episodes are like",
        f"theirs on every early fingerprint at once in {share(x['like'], x['seeds'])} seeds",
        f"{interval(x['wilson_lo'], x['wilson_hi'], True)} of `{variant}` (Wilson 95 %).{extra}",
    )


def claims_sentence(data: ReportData, variant: str) -> list[str]:
    """The verdicts of the primary scenario, family by family."""
    c = data.claims[
        data.claims["scenario"].astype(str).str.split(" [", regex=False).str[0] == variant
    ]
    items = []
    for prefix, name in (
        ("Q", "Q-learning (Fig. 4)"),
        ("D", "DQN (Figs. 6, 7)"),
        ("N", "the notebook's log"),
        ("C", "the controllers (Fig. 8)"),
    ):
        items.append(
            f"{name}: reproduced {_words(_ids(c, 'reproduced', prefix))}; not reproduced "
            f"{_words(_ids(c, 'not reproduced', prefix))}; inconclusive "
            f"{_words(_ids(c, 'inconclusive', prefix))}."
        )
    return [
        f"**The claims in `{variant}`** (the mean over {num(len(data.settings.get('seeds', [])))} seeds, by the rule below):",
        "",
        *bullets(items),
    ]


def claim_table(data: ReportData, variant: str) -> list[str]:
    """One row per claim in the primary scenario: the paper's sentence, the verdict, the
    probability one run does it, one line of why."""
    c = data.claims[
        data.claims["scenario"].astype(str).str.split(" [", regex=False).str[0] == variant
    ]
    rows = pd.DataFrame(
        {
            "#": c["id"],
            "the paper says": c["claim"],
            "verdict": c["verdict"],
            "one run does it (k/n, Wilson 95 %)": [_rate(data, variant, i) for i in c["id"]],
            "why: mean [95 % CI] over seeds": [
                f"{num(m)} {interval(lo, hi)} against {t}"
                for m, lo, hi, t in zip(c["mean"], c["ci_lo"], c["ci_hi"], c["target"], strict=True)
            ],
            "detail": ["[per scenario](#claims-by-scenario)"] * len(c),
        }
    )
    return [*heading(2, f"The paper's claims in `{variant}`"), table(rows), ""]


def build(data: ReportData) -> list[str]:
    """The headline and the primary claim table."""
    variant = data.settings["scenario"]
    out = heading(1, "Replication report: Rahman, Rashid & Hossain (2018), arXiv 1807.08272")
    if data.settings.get("quick"):
        out += [
            "> **Smoke test (`make replicate QUICK=1`): few episodes, short episodes. The verdicts",
            "> below test the pipeline, not the paper. The real report comes from `make replicate`.**",
            "",
        ]
    out += para(
        "Q-learning and DQN for a self-balancing robot, replicated in MuJoCo/dm_control.",
        "Generated by `notebooks/07_report.py` (`make replicate`); do not edit by hand.",
    )
    out += heading(2, "In short")
    out += world_sentence(data) + log_sentence(data, variant) + claims_sentence(data, variant)
    out += claim_table(data, variant)
    return out
