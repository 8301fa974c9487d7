"""The first call's cost: compiling the loops into an empty cache, against loading them
from a whole cache, each in a fresh process (``import replication.world.loops``).

    .venv/bin/python bench/compile_time.py --rounds 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

CODE = "import replication.world.loops as l; assert l.MODE == 'compiled'"


def once(cache: str) -> float:
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", CODE], check=True, env={**os.environ, "REPLICATION_CACHE": cache}
    )
    return time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    cold, warm, python = [], [], []
    for _ in range(a.rounds):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(once(cache))
            warm.append(once(cache))
        t = time.perf_counter()
        subprocess.run(
            [sys.executable, "-c", "import replication.world.loops"],
            check=True,
            env={**os.environ, "REPLICATION_KERNEL": "0"},
        )
        python.append(time.perf_counter() - t)
    print(
        f"import with compiling (empty cache): {statistics.median(cold):.1f} s (rounds {min(cold):.1f}-{max(cold):.1f})"
    )
    print(
        f"import from the cache:               {statistics.median(warm):.1f} s (rounds {min(warm):.1f}-{max(warm):.1f})"
    )
    print(f"import without numba (Python loops): {statistics.median(python):.1f} s")
    print(
        f"compile time, the difference:        {statistics.median(c - w for c, w in zip(cold, warm, strict=True)):.1f} s"
    )


if __name__ == "__main__":
    main()
