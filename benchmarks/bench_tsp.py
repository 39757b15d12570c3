"""Benchmark of :func:`swarm.routing.tsp.solve_tsp` against LKH-3 (elkai) and OR-Tools.

All solvers run in one process on the same random Euclidean instances (points
uniform in a 1000 m square, seeds ``0..seeds-1``):

* ``exact-51``: our exact solver on ``--n-exact`` nodes (median solve time),
  with elkai on the same instances for context;
* ``heur-201``: our heuristic (default budget), elkai (LKH-3, costs scaled to
  integers, ``--elkai-runs`` runs, and 1 run) and OR-Tools guided local search
  (``--ortools-s`` seconds) on ``--n-heur`` nodes; gaps are relative to the
  optimum, taken from our exact solver when it proves it within
  ``--opt-time-limit`` seconds and otherwise from the best of
  ``--elkai-ref-runs`` elkai runs (the "opt_source" column says which).

elkai and ortools are optional ``bench`` extras, imported here only.
Compare times as ratios within one run: the machine may be shared.

Usage::

    python benchmarks/bench_tsp.py [--seeds 5] [--json results.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import numpy.typing as npt

from swarm.routing.tsp import solve_tsp, tour_length

FloatMatrix = npt.NDArray[np.float64]


def instance(n: int, seed: int) -> FloatMatrix:
    """Euclidean distances (m) between ``n`` uniform points of a 1000 m square."""
    p = np.random.default_rng(seed).random((n, 2)) * 1000.0
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def integer_costs(d: FloatMatrix) -> list[list[int]]:
    """Costs scaled to integers up to 1e6 (elkai on float costs is far from optimal)."""
    scale = 1e6 / float(d.max())
    return np.rint(d * scale).astype(np.int64).tolist()


def run_elkai(d: FloatMatrix, runs: int) -> tuple[float, float]:
    """LKH-3 through elkai; returns (length on the float matrix, seconds)."""
    import elkai

    costs = integer_costs(d)
    t0 = time.perf_counter()
    tour = elkai.DistanceMatrix(costs).solve_tsp(runs=runs)
    elapsed = time.perf_counter() - t0
    if len(tour) > 1 and tour[0] == tour[-1]:
        tour = tour[:-1]
    if sorted(tour) != list(range(d.shape[0])):
        raise RuntimeError("elkai returned a tour that is not a permutation")
    return tour_length(d, np.asarray(tour, dtype=np.int64)), elapsed


def run_ortools(d: FloatMatrix, seconds: float) -> tuple[float, float]:
    """OR-Tools routing, guided local search; returns (length, seconds)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = d.shape[0]
    costs = integer_costs(d)
    t0 = time.perf_counter()
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)

    def cost(i: int, j: int) -> int:
        return costs[manager.IndexToNode(i)][manager.IndexToNode(j)]

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(cost))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(int(seconds * 1000))
    solution = routing.SolveWithParameters(params)
    elapsed = time.perf_counter() - t0
    if solution is None:
        raise RuntimeError("OR-Tools found no solution")
    tour = []
    index = routing.Start(0)
    while not routing.IsEnd(index):
        tour.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return tour_length(d, np.asarray(tour, dtype=np.int64)), elapsed


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """Call ``fn`` and return (result, seconds)."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Run every solver on every instance; returns the records and a summary."""
    # Compile the numba kernels (cached on disk after the first run).
    solve_tsp(instance(30, 99), method="exact")
    solve_tsp(instance(80, 99), method="heuristic")
    records: list[dict[str, Any]] = []
    for seed in range(args.seeds):
        d = instance(args.n_exact, seed)
        res, t_ours = timed(partial(solve_tsp, d, method="exact"))
        length_lkh, t_lkh = run_elkai(d, args.elkai_runs)
        records.append(
            {
                "task": f"exact-{args.n_exact}",
                "seed": seed,
                "opt": res.length if res.optimal else None,
                "opt_source": "exact" if res.optimal else None,
                "ours_exact": {"s": t_ours, "length": res.length, "optimal": res.optimal},
                "elkai": {"s": t_lkh, "length": length_lkh},
            }
        )
        print(f"exact-{args.n_exact} seed {seed}: ours {t_ours:.3f} s", file=sys.stderr)
    for seed in range(args.seeds):
        d = instance(args.n_heur, seed)
        ref = solve_tsp(d, method="exact", time_limit_s=args.opt_time_limit)
        if ref.optimal:
            opt, source = ref.length, "exact"
        else:
            best = min(run_elkai(d, args.elkai_runs)[0] for _ in range(args.elkai_ref_runs))
            opt, source = min(best, ref.length), f"elkai-best-of-{args.elkai_ref_runs}"
        heur, t_heur = timed(partial(solve_tsp, d, method="heuristic", seed=seed))
        length_lkh, t_lkh = run_elkai(d, args.elkai_runs)
        length_lkh1, t_lkh1 = run_elkai(d, 1)
        length_ort, t_ort = run_ortools(d, args.ortools_s)
        records.append(
            {
                "task": f"heur-{args.n_heur}",
                "seed": seed,
                "opt": opt,
                "opt_source": source,
                "opt_proof_s": ref.solve_s,
                "ours_heuristic": {
                    "s": t_heur,
                    "length": heur.length,
                    "kicks": heur.iterations,
                    "bound_gap": heur.gap,
                },
                "elkai": {"s": t_lkh, "length": length_lkh},
                "elkai_1run": {"s": t_lkh1, "length": length_lkh1},
                "ortools_gls": {"s": t_ort, "length": length_ort},
            }
        )
        print(
            f"heur-{args.n_heur} seed {seed}: opt from {source} ({ref.solve_s:.1f} s), "
            f"ours {t_heur:.3f} s",
            file=sys.stderr,
        )
    return {
        "config": vars(args),
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "records": records,
        "summary": summarise(records),
    }


def summarise(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median time and median/max gap per task and solver, with time ratios to ours."""
    rows: list[dict[str, Any]] = []
    for task in dict.fromkeys(r["task"] for r in records):
        recs = [r for r in records if r["task"] == task]
        solvers = [k for k in recs[0] if isinstance(recs[0][k], dict)]
        ours = next(s for s in solvers if s.startswith("ours"))
        t_ours = statistics.median(r[ours]["s"] for r in recs)
        for solver in solvers:
            times = [r[solver]["s"] for r in recs]
            gaps = [
                100.0 * (r[solver]["length"] / r["opt"] - 1.0) for r in recs if r["opt"] is not None
            ]
            rows.append(
                {
                    "task": task,
                    "solver": solver,
                    "median_s": statistics.median(times),
                    "max_s": max(times),
                    "time_ratio_to_ours": statistics.median(times) / t_ours,
                    "median_gap_pct": statistics.median(gaps) if gaps else None,
                    "max_gap_pct": max(gaps) if gaps else None,
                    "opt_sources": sorted({str(r["opt_source"]) for r in recs}),
                }
            )
    return rows


def print_table(summary: list[dict[str, Any]]) -> None:
    """Human-readable table of the summary."""
    head = (
        f"{'task':<10} {'solver':<15} {'median s':>9} {'max s':>8} {'x ours':>7} "
        f"{'med gap %':>10} {'max gap %':>10}  optimum from"
    )
    print(head)
    print("-" * len(head))
    for row in summary:
        med = "-" if row["median_gap_pct"] is None else f"{row['median_gap_pct']:.3f}"
        mx = "-" if row["max_gap_pct"] is None else f"{row['max_gap_pct']:.3f}"
        print(
            f"{row['task']:<10} {row['solver']:<15} {row['median_s']:>9.3f} {row['max_s']:>8.3f} "
            f"{row['time_ratio_to_ours']:>7.2f} {med:>10} {mx:>10}  {', '.join(row['opt_sources'])}"
        )


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="instances per size (default 5)")
    parser.add_argument("--n-exact", type=int, default=51, help="nodes, exact task")
    parser.add_argument("--n-heur", type=int, default=201, help="nodes, heuristic task")
    parser.add_argument("--elkai-runs", type=int, default=10, help="LKH runs per elkai call")
    parser.add_argument("--elkai-ref-runs", type=int, default=5, help="elkai calls for a reference")
    parser.add_argument("--ortools-s", type=float, default=2.0, help="OR-Tools time limit, s")
    parser.add_argument(
        "--opt-time-limit", type=float, default=60.0, help="exact proof budget per instance, s"
    )
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    out = bench(args)
    print_table(out["summary"])
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
