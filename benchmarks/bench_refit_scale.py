"""The ground's local re-fit at basin scale: its own cost, and the re-fit projected to a cluster.

A re-fit of the posterior (``swarm.sensing.posterior.fit_local``) runs the flood
model at a star design of 2k + 1 points (9 for 4 parameters) and fits a linear
surrogate of every field through them. On a cluster the 9 runs are parallel, so
a re-fit costs about one member's run, the transfer of the 9 results to the
ground, and the fit on the ground. This script measures the last part: it
feeds ``fit_local`` 9 stored members of a build's ``--keep-members`` file (the
model's real fields; which parameters they had does not matter to the cost) over
a window of ``--fraction`` of the grid's rows, and times it (median of
``--repeats``) with its peak memory (``tracemalloc``, which sees numpy's
allocations). Its anchor is the same fit on the whole window at ``--fraction``
and at half of it: the cost is linear in the cells, and the script prints both so the
projection to the full grid is checked, not assumed.

Then the projection: ``ceil(9 / workers)`` member runs of ``--member-s`` seconds
(measured by ``benchmarks/bench_cluster.py``), plus the 9 results (vx, vy,
depth, float64) over a ``--link-gbit`` link, plus the fit at full extent::

    python benchmarks/bench_refit_scale.py --members-file members/train.h5 \\
        --fraction 0.25 --member-s 80 --workers 32 --json
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET_S = 60.0  # issue #19: a re-fit at full extent on a 32-worker cluster


def _fields(train: Any, rows: int) -> np.ndarray:
    """(9, T, rows, nx, 3) float64: 9 members' vx, vy, depth over the first ``rows`` rows."""
    t, _, nx = train.shapes["vx"]
    cells = rows * nx
    out = np.empty((9, t, rows, nx, 3))
    for j, v in enumerate(("vx", "vy", "depth")):
        out[..., j] = train.block(v, 0, cells)[:9].reshape(9, t, rows, nx)
    return out


def _time_fit(fields: np.ndarray, repeats: int) -> dict[str, float]:
    from swarm.sensing.posterior import fit_local

    k = 4
    cov = np.diag([0.3, 0.2, 0.1, 0.05])
    times = []
    peak = 0
    for _ in range(repeats):
        tracemalloc.start()
        t0 = time.perf_counter()
        fit_local(lambda pts: fields[: len(pts)], np.zeros(k), cov)
        times.append(time.perf_counter() - t0)
        peak = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    return {
        "median_s": statistics.median(times),
        "peak_gb": peak / 1e9,
        "cells": fields[0, 0, ..., 0].size,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--members-file", required=True, help="a build's --keep-members train.h5")
    p.add_argument("--fraction", type=float, default=0.25, help="share of the rows fitted")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--member-s", type=float, required=True, help="one member's run, s")
    p.add_argument("--workers", type=int, default=32)
    p.add_argument("--link-gbit", type=float, default=10.0, help="workers -> ground, Gbit/s")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    if not 0 < a.fraction <= 1:
        p.error("--fraction must be in (0, 1]")

    from swarm.pce.members import MemberStore

    train = MemberStore.open(a.members_file)
    try:
        t, ny, nx = train.shapes["vx"]
        rows = max(2, round(a.fraction * ny))
        half = _time_fit(_fields(train, rows // 2), a.repeats)
        whole = _time_fit(_fields(train, rows), a.repeats)
    finally:
        train.close()
    scale = ny * nx / whole["cells"]
    fit_full_s = whole["median_s"] * scale
    peak_full_gb = whole["peak_gb"] * scale
    result_bytes = 9 * t * ny * nx * 3 * 8
    transfer_s = result_bytes * 8 / (a.link_gbit * 1e9)
    runs_s = math.ceil(9 / a.workers) * a.member_s
    total = runs_s + transfer_s + fit_full_s
    res = {
        "grid": [ny, nx], "steps": t, "window_rows": rows, "half": half, "whole": whole,
        "linearity": (whole["median_s"] / whole["cells"]) / (half["median_s"] / half["cells"]),
        "fit_full_s": fit_full_s, "fit_full_peak_gb": peak_full_gb,
        "results_gb": result_bytes / 1e9, "transfer_s": transfer_s, "runs_s": runs_s,
        "workers": a.workers, "member_s": a.member_s, "link_gbit": a.link_gbit,
        "projected_refit_s": total, "target_s": TARGET_S, "met": total <= TARGET_S,
        "date": time.strftime("%Y-%m-%d"),
    }  # fmt: skip
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"fit_local on {rows} of {ny} rows x {nx}, {t} steps: {whole['median_s']:.2f} s, "
          f"peak {whole['peak_gb']:.2f} GB; on {rows // 2} rows {half['median_s']:.2f} s "
          f"(per cell, whole / half: {res['linearity']:.2f})")  # fmt: skip
    print(f"full extent: fit {fit_full_s:.1f} s, peak {peak_full_gb:.1f} GB; 9 results "
          f"{res['results_gb']:.1f} GB over {a.link_gbit:g} Gbit/s {transfer_s:.1f} s; runs "
          f"{runs_s:.0f} s on {a.workers} workers")  # fmt: skip
    print(
        f"projected re-fit: {total:.0f} s (target <= {TARGET_S:g} s): "
        f"{'met' if res['met'] else 'not met'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
