"""Extracts the authors' printed output into ``replication/assets/authors/`` (provenance tool).

The DQN notebook of the authors' public code prints two things that fingerprint the world
their experiments ran in: the replay memory after the random pre-fill (cell 23, the
``memory`` expression after cell 22's loop) and the training loop's episode log (cell 28's
stdout). This tool copies both outputs verbatim (they are numbers, not code) and writes
``source.json`` naming where they come from, with the SHA-256 of each file::

    python tools/extract_authors_output.py /path/to/SelfBalanceDeepRLQ.ipynb --commit <sha>

The notebook is ``Notebook/SelfBalanceDeepRLQ.ipynb`` of github.com/sezan92/self_balancing_robot
(e.g. ``git show <commit>:Notebook/SelfBalanceDeepRLQ.ipynb > nb.ipynb``). The parsed
forms are read by :mod:`replication.authors`; ``tests/test_authors.py`` checks them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

OUT = Path(__file__).resolve().parent.parent / "replication" / "assets" / "authors"
REPOSITORY = "https://github.com/sezan92/self_balancing_robot"
NOTEBOOK = "Notebook/SelfBalanceDeepRLQ.ipynb"
#: (file written, cell index, what it is)
CELLS = (
    (
        "prefill_memory.txt",
        23,
        "replay memory after the 1000-step random pre-fill (execute_result of `memory`)",
    ),
    (
        "episode_log.txt",
        28,
        "stdout of the training loop (1500 episodes, 2x40 ReLU, gamma 0.9, alpha 0.7)",
    ),
)


def cell_text(nb: dict, index: int) -> str:
    """The printed output of one cell: its execute_result text, else its stdout streams."""
    outputs = nb["cells"][index].get("outputs", [])
    results = [o for o in outputs if o.get("output_type") == "execute_result"]
    if results:
        return "".join(results[0]["data"]["text/plain"])
    return "".join("".join(o.get("text", "")) for o in outputs if o.get("name") == "stdout")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("notebook", type=Path, help="path to SelfBalanceDeepRLQ.ipynb")
    ap.add_argument("--commit", required=True, help="commit of the repository the notebook is from")
    args = ap.parse_args()
    nb = json.loads(args.notebook.read_text())
    OUT.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, index, what in CELLS:
        text = cell_text(nb, index)
        if not text:
            raise SystemExit(f"cell {index} of {args.notebook} has no printed output")
        (OUT / name).write_text(text)
        files[name] = {
            "cell_index": index,
            "execution_count": nb["cells"][index].get("execution_count"),
            "what": what,
            "sha256": hashlib.sha256(text.encode()).hexdigest(),
            "characters": len(text),
        }
    source = {
        "repository": REPOSITORY,
        "commit": args.commit,
        "notebook": NOTEBOOK,
        "files": files,
        "controllers": "No controller response is printed or plotted in the authors' code: "
        "Notebook/Controllers.ipynb cell 17 plots only the fuzzy memberships (the controller's "
        "definition, reproduced in replication.controllers.FuzzyConfig); the PID/fuzzy/LQR "
        "responses exist only as videos (Notebook/Video/*.mp4).",
    }
    (OUT / "source.json").write_text(json.dumps(source, indent=2) + "\n")
    print(f"wrote {', '.join(files)} and source.json to {OUT}")


if __name__ == "__main__":
    main()
