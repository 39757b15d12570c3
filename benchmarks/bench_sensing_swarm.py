"""Benchmark of the swarm drop planner's certified gap (greedy against the relaxation bounds).

The canyon scenario's first-order PCE database (20 members, 10 hold-out; built
once and cached, ``--db``) gives the linear model; 8 UAVs start at random
distinct wet cells (prior velocity spread > 0.01 m/s at ``--first-step``) and
plan 3 drops each (300 m reach, 50 x 50 cells of 40 x 30 m, sigma_e = 0.05 m/s,
A-optimal), seeds ``0..seeds-1``. Per seed:

* ``greedy``: :func:`swarm.sensing.select.plan_drops` (greedy with exchange moves);
* ``fw``: :func:`swarm.sensing.relax.drop_plan_bound`, Frank-Wolfe over the hull
  of plans with distinct cells (min-cost-flow oracle); its best vertex
  (``incumbent``) is a plan too, checked (reach, distinct cells) and re-scored
  here from its stacked rows;
* ``fw-free``: the same without the distinct cells (per-UAV DP oracle);
* ``cvxpy``: the Joshi-Boyd SDP, on the first ``--cvxpy-seeds`` seeds only (tens
  of seconds to minutes each), without the distinct cells unless
  ``--cvxpy-distinct``.

Gaps are certified: (plan value - lower bound) / lower bound. The target of the
issue is a replanning (plan + bound) within 2 s with a certified gap <= 5 %.
Compare times as ratios within one run: the machine may be shared.

Usage::

    python benchmarks/bench_sensing_swarm.py [--seeds 5] [--cvxpy-seeds 1] [--json results.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from swarm.sensing.design import criterion
from swarm.sensing.model import LinearModel, linear_model
from swarm.sensing.relax import certified_gap, drop_plan_bound
from swarm.sensing.select import plan_drops

SPACING = (40.0, 30.0)
SHAPE = (50, 50)


def canyon_model(path: Path) -> LinearModel:
    """The canyon database's linear model, building the database if ``path`` is missing."""
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database
    from swarm.pce.database import read_database

    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        tmp = path.with_suffix(".part.h5")
        build_database(
            load_scenario("canyon"), tmp, members=20, holdout=10, order=1, progress=False
        )
        tmp.replace(path)
        print(f"built {path} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return linear_model(read_database(path))


def rescore(lm: LinearModel, starts: Any, cells: Any, args: argparse.Namespace) -> float:
    """The incumbent's A-optimal value from its stacked rows, after checking it is a plan.

    Independent of the bound's code: reach from the start and between drops
    (``--radius``), distinct cells per step, then :func:`swarm.sensing.criterion`.
    """
    hx, hy = SPACING
    prev = np.asarray(starts)
    for s in range(cells.shape[1]):
        step = np.hypot((cells[:, s, 0] - prev[:, 0]) * hy, (cells[:, s, 1] - prev[:, 1]) * hx)
        if (step > args.radius * (1 + 1e-12)).any():
            raise SystemExit(f"incumbent moves {step.max():.1f} m > {args.radius} m at step {s}")
        if len({(int(r), int(c)) for r, c in cells[:, s]}) < len(cells):
            raise SystemExit(f"incumbent has two UAVs in one cell at step {s}")
        prev = cells[:, s]
    rows = np.vstack(
        [lm.rows(args.first_step + s, cells[:, s]).reshape(-1, lm.k) for s in range(cells.shape[1])]
    )
    return criterion("a_opt", rows, sigma_e=args.sigma_e, prior_info=np.eye(lm.k))


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """Call ``fn`` and return (result, seconds)."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Plan and bound every seed; returns the records and a summary."""
    lm = canyon_model(Path(args.db))
    if lm.k != args.k:
        raise SystemExit(f"the database has k = {lm.k} parameters, expected {args.k}")
    common: dict[str, Any] = dict(
        horizon=args.horizon, first_step=args.first_step, radius_m=args.radius,
        spacing=SPACING, shape=SHAPE, k=lm.k, sigma_e=args.sigma_e,
    )  # fmt: skip
    wet = np.argwhere(lm.std_prior.max(axis=-1)[args.first_step] > 0.01)
    # compile the numba kernels (cached on disk after the first run)
    warm = wet[:2]
    plan_drops(lm.rows, warm, **common)
    drop_plan_bound(lm.rows, warm, **common)
    drop_plan_bound(lm.rows, warm, distinct_cells=False, **common)
    records: list[dict[str, Any]] = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        starts = wet[rng.choice(len(wet), args.uavs, replace=False)]
        greedy, t_greedy = timed(partial(plan_drops, lm.rows, starts, **common))
        rel, t_rel = timed(partial(plan_drops, lm.rows, starts, method="relaxed", **common))
        fw = drop_plan_bound(lm.rows, starts, tol=args.tol, **common)
        free = drop_plan_bound(lm.rows, starts, tol=args.tol, distinct_cells=False, **common)
        check = rescore(lm, starts, fw.incumbent, args)
        rec: dict[str, Any] = {
            "seed": seed,
            "starts": starts.tolist(),
            "greedy": {"s": t_greedy, "value": greedy.value},
            "relaxed": {"s": t_rel, "value": rel.value, "lower": rel.lower_bound},
            "fw": {
                "s": fw.seconds,
                "iterations": fw.iterations,
                "lower": fw.lower,
                "relaxed": fw.relaxed,
                "incumbent_value": fw.incumbent_value,
                "incumbent_rescored": check,
            },
            "fw_free": {"s": free.seconds, "iterations": free.iterations, "lower": free.lower},
            "gap_pct": {
                "greedy_vs_fw": 100.0 * certified_gap(greedy.value, fw),
                "incumbent_vs_fw": 100.0 * certified_gap(fw.incumbent_value, fw),
                "best_vs_fw": 100.0 * certified_gap(min(greedy.value, fw.incumbent_value), fw),
                "greedy_vs_fw_free": 100.0 * certified_gap(greedy.value, free),
                "relaxed_own_bound": 100.0 * certified_gap(rel.value, float(rel.lower_bound)),
            },
        }
        if not abs(check - fw.incumbent_value) <= 1e-9 * check:
            raise SystemExit(f"incumbent rescored {check} != {fw.incumbent_value}")
        if seed < args.cvxpy_seeds:
            jb = drop_plan_bound(
                lm.rows, starts, method="cvxpy", distinct_cells=args.cvxpy_distinct, **common
            )
            rec["cvxpy"] = {
                "s": jb.seconds,
                "iterations": jb.iterations,
                "lower": jb.lower,
                "method": jb.method,
                "distinct_cells": args.cvxpy_distinct,
            }
            rec["gap_pct"]["greedy_vs_cvxpy"] = 100.0 * certified_gap(greedy.value, jb)
        records.append(rec)
        print(
            f"seed {seed}: greedy {t_greedy:.3f} s, fw {fw.seconds:.3f} s "
            f"({fw.iterations} oracle calls), greedy gap {rec['gap_pct']['greedy_vs_fw']:.1f} %"
            + (f", cvxpy {rec['cvxpy']['s']:.1f} s" if "cvxpy" in rec else ""),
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


def _med(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians (and maxima) of times and certified gaps; time ratios to the greedy planner."""
    t_greedy = [r["greedy"]["s"] for r in records]
    t_fw = [r["fw"]["s"] for r in records]
    t_free = [r["fw_free"]["s"] for r in records]
    t_jb = [r["cvxpy"]["s"] for r in records if "cvxpy" in r]
    replan = [a + b for a, b in zip(t_greedy, t_fw, strict=True)]
    gaps = {
        key: [r["gap_pct"][key] for r in records if key in r["gap_pct"]]
        for key in records[0]["gap_pct"]
    }
    gaps.setdefault("greedy_vs_cvxpy", [])
    med_greedy = statistics.median(t_greedy)
    series = [
        ("greedy", t_greedy),
        ("fw", t_fw),
        ("fw_free", t_free),
        ("cvxpy", t_jb),
        ("greedy+fw", replan),
        ("relaxed", [r["relaxed"]["s"] for r in records]),
    ]
    times = {
        name: {
            "median": _med(ts),
            "max": max(ts) if ts else None,
            "ratio_to_greedy": statistics.median(ts) / med_greedy if ts else None,
        }
        for name, ts in series
    }
    return {
        "times_s": times,
        "gap_pct": {
            key: {"median": _med(v), "max": max(v) if v else None} for key, v in gaps.items()
        },
        "fw_iterations_median": _med([r["fw"]["iterations"] for r in records]),
        "cvxpy_over_fw_free_lower": [
            r["cvxpy"]["lower"] / r["fw_free"]["lower"] for r in records if "cvxpy" in r
        ],
    }


def print_table(out: dict[str, Any]) -> None:
    """Human-readable tables of the records and the summary."""
    head = (
        f"{'seed':>4} {'greedy s':>9} {'fw s':>7} {'it':>3} {'value':>8} {'lower':>8} "
        f"{'gap %':>6} {'inc gap %':>9} {'free lower':>10} {'cvxpy s':>8} {'cvxpy lower':>11}"
    )
    print(head)
    print("-" * len(head))
    for r in out["records"]:
        jb = r.get("cvxpy")
        print(
            f"{r['seed']:>4} {r['greedy']['s']:>9.3f} {r['fw']['s']:>7.3f} "
            f"{r['fw']['iterations']:>3} {r['greedy']['value']:>8.4f} {r['fw']['lower']:>8.4f} "
            f"{r['gap_pct']['greedy_vs_fw']:>6.1f} {r['gap_pct']['incumbent_vs_fw']:>9.2f} "
            f"{r['fw_free']['lower']:>10.4f} "
            + (f"{jb['s']:>8.1f} {jb['lower']:>11.4f}" if jb else f"{'-':>8} {'-':>11}")
        )
    s = out["summary"]
    print()
    print(f"{'time':<10} {'median s':>9} {'max s':>8} {'x greedy':>9}")
    for name, t in s["times_s"].items():
        if t["median"] is None:
            continue
        print(f"{name:<10} {t['median']:>9.3f} {t['max']:>8.3f} {t['ratio_to_greedy']:>9.2f}")
    print()
    print(f"{'certified gap':<18} {'median %':>9} {'max %':>8}")
    for name, g in s["gap_pct"].items():
        if g["median"] is None:
            continue
        print(f"{name:<18} {g['median']:>9.2f} {g['max']:>8.2f}")
    rep = s["times_s"]["greedy+fw"]["median"]
    gap = s["gap_pct"]["greedy_vs_fw"]["median"]
    inc = s["gap_pct"]["best_vs_fw"]["median"]
    fw_alone = s["times_s"]["fw"]["median"]
    inc_alone = s["gap_pct"]["incumbent_vs_fw"]["median"]
    rt = s["times_s"]["relaxed"]["median"]
    rg = s["gap_pct"]["relaxed_own_bound"]["median"]
    rgmax = s["gap_pct"]["relaxed_own_bound"]["max"]
    print()
    print(
        f"plan_drops(method='relaxed'), plan and certificate in one call: {rt:.2f} s median, "
        f"certified gap {rg:.2f} % median, {rgmax:.2f} % max "
        f"({'met' if rt <= 2 and rgmax <= 5 else 'NOT met'} against <= 2 s and <= 5 %)"
    )
    print(
        f"target: replanning <= 2 s with a certified gap <= 5 %: greedy + fw bound "
        f"{rep:.2f} s median, greedy gap {gap:.1f} % median "
        f"({'met' if rep <= 2 and gap <= 5 else 'NOT met'}); best of greedy and fw "
        f"incumbent {inc:.2f} % median ({'met' if rep <= 2 and inc <= 5 else 'NOT met'}); "
        f"fw alone (its incumbent as the plan) {fw_alone:.2f} s, {inc_alone:.2f} % median"
    )


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="random swarms (default 5)")
    parser.add_argument("--uavs", type=int, default=8, help="UAVs (default 8)")
    parser.add_argument("--horizon", type=int, default=3, help="drops per UAV (default 3)")
    parser.add_argument("--first-step", type=int, default=10, help="database step (default 10)")
    parser.add_argument("--radius", type=float, default=300.0, help="reach, m (default 300)")
    parser.add_argument("--sigma-e", type=float, default=0.05, help="error sd, m/s")
    parser.add_argument("--k", type=int, default=4, help="parameters of the database")
    parser.add_argument("--tol", type=float, default=1e-3, help="fw tolerance (default 1e-3)")
    parser.add_argument(
        "--cvxpy-seeds", type=int, default=1, help="seeds also bounded by the SDP (default 1)"
    )
    parser.add_argument(
        "--cvxpy-distinct", action="store_true", help="SDP with distinct cells (minutes)"
    )
    parser.add_argument(
        "--db",
        default=str(Path(tempfile.gettempdir()) / "floodswarm-bench" / "canyon_m20_h10_o1.h5"),
        help="cached canyon database (built if missing)",
    )
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.uavs < 1 or args.horizon < 1:
        parser.error("--seeds, --uavs and --horizon must be >= 1")
    out = bench(args)
    print_table(out)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
