"""Compares two run stores run by run: the same runs, the same numbers, bit for bit.

Two stores made by different code versions hold the same runs under different keys (the
key hashes the code). This script pairs them by the run's fully resolved configuration
without its code version (``spec.json``'s ``config`` minus ``code``), then compares each
pair's per-episode table (every column but ``wall_time_s``) and final agent state
(``state.npz`` arrays, ``state.pt`` tensors, loaded safely) exactly. Optionally it also
checks the tidy tables committed under ``results/data`` against the new store.

    python tools/compare_runs.py /tmp/old-results/runs results/runs --data results/data

A configuration field renamed between the versions is mapped with ``--rename
OLD=NEW`` (dotted: ``agent.target=agent.goal_return``), applied to the old store's
configurations before pairing.

Prints one line per difference and a summary; exits 1 if any run differs or is missing.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

EPISODE_COLUMNS = [
    "episode",
    "return",
    "length",
    "terminated",
    "truncated",
    "epsilon",
    "loss",
    "diverged",
]


def _identity(config: dict) -> str:
    return json.dumps({k: v for k, v in config.items() if k != "code"}, sort_keys=True)


def renamed(config: dict, renames: dict[str, str]) -> dict:
    """``config`` with each dotted field ``old`` of ``renames`` moved to its new name.

    Raises:
        KeyError: a field to rename is absent (the mapping does not fit this store).
    """
    out = json.loads(json.dumps(config))
    for old, new in renames.items():
        *head, leaf = old.split(".")
        *new_head, new_leaf = new.split(".")
        src = out
        for part in head:
            src = src[part]
        value = src.pop(leaf)
        dst = out
        for part in new_head:
            dst = dst.setdefault(part, {})
        dst[new_leaf] = value
    return out


def index(root: Path, renames: dict[str, str] | None = None) -> dict[str, Path]:
    """Run identity -> run directory, for every complete run of a store (its configs
    renamed first with ``renames``)."""
    out = {}
    for d in sorted(root.iterdir()):
        spec = d / "spec.json"
        if (d / "meta.json").is_file() and spec.is_file():
            config = json.loads(spec.read_text())["config"]
            out[_identity(renamed(config, renames or {}))] = d
    return out


def _state(d: Path) -> dict[str, np.ndarray]:
    if (d / "state.pt").is_file():
        return {k: v.numpy() for k, v in torch.load(d / "state.pt", weights_only=True).items()}
    with np.load(d / "state.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _table(d: Path) -> pd.DataFrame:
    return pd.read_parquet(io.BytesIO((d / "episodes.parquet").read_bytes()))[EPISODE_COLUMNS]


def compare(old: Path, new: Path, renames=None) -> tuple[int, int, list[str]]:
    """(runs compared, runs identical, differences)."""
    a, b = index(old, renames), index(new)
    problems = [
        f"missing in {new}: {json.loads(k)['kind']} run {a[k].name}"
        for k in sorted(set(a) - set(b))
    ]
    same = 0
    for k in sorted(set(a) & set(b)):
        da, db = a[k], b[k]
        ok = _table(da).equals(_table(db))
        if not ok:
            problems.append(f"table differs: {da.name} (old) vs {db.name} (new)")
        sa, sb = _state(da), _state(db)
        if sa.keys() != sb.keys() or any(not np.array_equal(sa[x], sb[x]) for x in sa):
            problems.append(f"state differs: {da.name} (old) vs {db.name} (new)")
            ok = False
        same += ok
    return len(set(a) & set(b)), same, problems


def check_data_by_config(data: Path, old: Path, new: Path, renames=None) -> tuple[int, list[str]]:
    """The committed tidy tables against the new store, runs found by the old store's keys."""
    a, b = index(old, renames), index(new)
    old_by_key = {d.name: k for k, d in a.items()}
    problems, n = [], 0
    for f in sorted(data.glob("*_episodes.parquet")):
        table = pd.read_parquet(f)
        # a run can appear under several labels (05's variants that are one scenario):
        # one group per run and label
        labels = [
            "key",
            *[c for c in table.columns if c not in (*EPISODE_COLUMNS, "key", "wall_time_s")],
        ]
        for label, rows in table.astype({c: str for c in labels}).groupby(labels, sort=False):
            key = label[0]
            n += 1
            ident = old_by_key.get(key)
            if ident is None or ident not in b:
                problems.append(f"{f.name}: run {key} not found in both stores")
                continue
            if not rows[EPISODE_COLUMNS].reset_index(drop=True).equals(_table(b[ident])):
                problems.append(f"{f.name}: run {label} differs from {b[ident].name}")
    return n, problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("old", type=Path, help="the run store of the old code")
    p.add_argument("new", type=Path, help="the run store of the new code")
    p.add_argument("--data", type=Path, help="committed tidy tables (results/data) to check too")
    p.add_argument(
        "--rename",
        action="append",
        default=[],
        metavar="OLD=NEW",
        help="a config field renamed since the old store, dotted (agent.target=agent.goal_return)",
    )
    a = p.parse_args(argv)
    renames = {}
    for item in a.rename:
        old, sep, new = item.partition("=")
        if not sep or not old or not new:
            p.error(f"--rename takes OLD=NEW (dotted field names), got {item!r}")
        renames[old] = new
    n, same, problems = compare(a.old, a.new, renames)
    print(
        f"runs in {a.old}: {len(index(a.old, renames))}; compared: {n}; "
        f"tables and states identical: {same}"
    )
    if a.data is not None:
        m, more = check_data_by_config(a.data, a.old, a.new, renames)
        print(
            f"run tables in {a.data}/*_episodes.parquet: {m}; identical to the new store: {m - len(more)}"
        )
        problems += more
    for q in problems:
        print(q)
    print("IDENTICAL" if not problems else f"{len(problems)} DIFFERENCES")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
