"""The cluster path against local workers, measured side by side in one run.

The same sweep of N tiny runs (Q-learning, ``learnable``), each time into an empty runs
directory, on

  (a) local, 1 worker   (in this process: a single worker runs the batches in-process)
  (b) local, 2 workers, cold  (the spawn pool of :mod:`replication.runs.pool`, started
                         by this sweep)
  (b') local, 2 workers, warm (the same pool, kept from (b): as every later sweep of a
                         notebook or script uses it)
  (c) Dask, 1 worker    (a real cluster of separate processes: ``dask scheduler`` and
                         ``dask worker --nthreads 1``, :class:`replication.runs.cluster.Cluster`)
  (d) Dask, 2 workers

Each cluster is started (and its workers registered) and warmed by an untimed sweep of one
tiny run per worker before the clock starts: a Dask worker imports the package and loads
the compiled loops once per cluster, as under the pipeline, whose cluster outlives its
sweeps. A local pool is started by a process's first sweep (spawn, import, the compiled
loops' cache loaded) and kept warm for its later ones: (b) pays the start, (b') does not,
nor does (a).
The sweep's own connection to the scheduler is timed, as under the pipeline. It prints each
configuration's wall time, the speed-up from 1 to 2 workers of each executor, and Dask's
overhead per run against local workers, (T_dask - T_local) / N: submission, the specs out,
the run's files back, and the scheduler's round trips. Rounds are interleaved, the median
reported, because the machine is shared and noisy.

    .venv/bin/python bench/cluster_speed.py --runs 16 --episodes 300 --rounds 2
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from replication.runs import cluster, pool, sweep
from replication.runs.spec import grid


def timed(specs, tmp: Path, name: str, **where) -> tuple[float, float]:
    """Seconds of one sweep of ``specs`` into a new runs directory, and the runs' own
    training time summed (each run's last ``wall_time_s``)."""
    root = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=tmp))
    t = time.perf_counter()
    table = sweep.run_sweep(specs, root=root, progress=False, **where)
    wall = time.perf_counter() - t
    assert len(table.attrs["sweep"]["computed"]) == len(specs), "every run computed"
    return wall, float(table.groupby("key")["wall_time_s"].max().sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=16, help="runs in the sweep (N)")
    ap.add_argument("--episodes", type=int, default=300, help="episodes per run")
    ap.add_argument("--iterations", type=int, default=300, help="iteration cap per episode")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (median kept)")
    args = ap.parse_args()
    n = args.runs
    seeds = list(range(n))
    configs = ("local 1", "local 2 cold", "local 2 warm", "dask 1", "dask 2")
    times: dict[str, list[float]] = {c: [] for c in configs}
    trained: dict[str, list[float]] = {c: [] for c in configs}
    with tempfile.TemporaryDirectory(prefix="cluster-speed-") as tmp:
        for r in range(args.rounds):
            # A new seed range per round: nothing is ever cached.
            specs = grid(
                "qlearning",
                scenario="learnable",
                seeds=[s + r * n for s in seeds],
                episodes=args.episodes,
                iterations=args.iterations,
            )
            out = {"local 1": timed(specs, Path(tmp), "l1", executor="local", workers=1)}
            pool.close()  # (b) starts its pool; (b') reuses it
            out["local 2 cold"] = timed(specs, Path(tmp), "l2c", executor="local", workers=2)
            out["local 2 warm"] = timed(specs, Path(tmp), "l2w", executor="local", workers=2)
            for w in (1, 2):
                with cluster.Cluster(workers=w) as c:
                    warm = grid("qlearning", scenario="learnable", seeds=[10_000 + 10 * r + i for i in range(w)],
                                episodes=1, iterations=10)  # fmt: skip
                    timed(warm, Path(tmp), f"w{w}", address=c.address)
                    out[f"dask {w}"] = timed(specs, Path(tmp), f"d{w}", address=c.address)
            for c, (wall, own) in out.items():
                times[c].append(wall)
                trained[c].append(own)
            print(f"round {r + 1}: " + ", ".join(f"{c} {times[c][-1]:.2f} s" for c in configs))
    t = {c: statistics.median(v) for c, v in times.items()}
    print(
        f"\nsweep of {n} tiny runs ({args.episodes} episodes x <= {args.iterations} "
        f"iterations, Q-learning, learnable), median of {args.rounds} rounds:"
    )
    for c in configs:
        own = statistics.median(trained[c])
        print(
            f"  {c}: {t[c]:7.2f} s ({t[c] / n:.3f} s per run; the runs' own training {own:.2f} s)"
        )
    print("speed-up 1 -> 2 workers:")
    print(
        f"  local, cold pool: {t['local 1'] / t['local 2 cold']:.2f}x   "
        f"local, warm pool: {t['local 1'] / t['local 2 warm']:.2f}x   "
        f"dask: {t['dask 1'] / t['dask 2']:.2f}x"
    )
    start = t["local 2 cold"] - t["local 2 warm"]
    print(f"a local pool's start (cold - warm): {start:.2f} s, paid once per process")
    print("Dask against local (warm pool), same workers (wall ratio; overhead per run):")
    for w in (1, 2):
        d, loc = t[f"dask {w}"], t["local 1" if w == 1 else "local 2 warm"]
        print(
            f"  {w} worker{'s' if w > 1 else ''}: {d / loc:.2f}x; {(d - loc) / n * 1e3:+.0f} ms per run"
        )


if __name__ == "__main__":
    main()
