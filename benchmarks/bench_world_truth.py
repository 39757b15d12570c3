"""World-truth benchmark: what the model-error truth costs and how far it is from the model.

Case: the bundled ``canyon`` scenario at its nominal parameters (prior means,
``xi = 0``), truth seed ``--seed``.

Reported:

``build``
    Wall time of one :class:`~swarm.world.World` build with the default
    truth (``TruthSpec()``: refine 2, rain sigma 0.3, correlation 400 m; the
    fine run plus the rain field), of one with ``kind="same-model"``, and of
    one coarse ensemble member (:func:`swarm.pce.build.run_member`, what the
    ground runs); median of ``--repeat`` runs after one warm-up (numba
    compilation excluded).
``difference``
    At database step ``--step`` (flood time ``(step + 1) * 90 s``): the truth
    averaged back to the map grid (the mean of each coarse cell's fine cells)
    against the coarse member, RMS over the cells wet (depth > 1 cm) in
    either, for the depth (m) and the velocity vector (m/s), with the RMS of
    the coarse field for scale; for the default truth and for the finer grid
    alone (``rain_sigma = 0``).

Run: ``python benchmarks/bench_world_truth.py [--repeat 3] [--step 15] [--seed 0] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from swarm.flood import load_scenario
from swarm.pce.build import run_member
from swarm.world import TruthSpec, World

WET_M = 0.01


def _median_s(fn: Callable[[], Any], repeat: int) -> float:
    fn()  # warm-up: numba compilation, caches
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _difference(world: World, coarse: dict[str, np.ndarray], step: int) -> dict[str, float]:
    """RMS of truth (averaged to the map grid) minus the coarse member at one step."""
    ny, nx = world.grid.shape
    r = world.truth_grid.ny // ny

    def back(f: np.ndarray) -> np.ndarray:
        return f[step + 1].reshape(ny, r, nx, r).mean(axis=(1, 3))

    d_t, vx_t, vy_t = back(world.depth), back(world.vx), back(world.vy)
    d_c, vx_c, vy_c = coarse["depth"][step], coarse["vx"][step], coarse["vy"][step]
    wet = (d_t > WET_M) | (d_c > WET_M)
    dv2 = (vx_t - vx_c) ** 2 + (vy_t - vy_c) ** 2
    return {
        "wet_cells": int(wet.sum()),
        "depth_rms_m": float(np.sqrt(np.mean((d_t - d_c)[wet] ** 2))),
        "depth_coarse_rms_m": float(np.sqrt(np.mean(d_c[wet] ** 2))),
        "velocity_rms_m_s": float(np.sqrt(np.mean(dv2[wet]))),
        "velocity_coarse_rms_m_s": float(np.sqrt(np.mean((vx_c**2 + vy_c**2)[wet]))),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--step", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    sc = load_scenario("canyon")
    xi = np.zeros(len(sc.priors))
    params = np.array([p.mean for p in sc.priors])
    specs = {"model_error": TruthSpec(), "same_model": TruthSpec(kind="same-model")}
    build = {
        name: _median_s(lambda s=spec: World(sc, xi, truth=s, seed=args.seed), args.repeat)
        for name, spec in specs.items()
    }
    build["coarse_member"] = _median_s(lambda: run_member(sc, params), args.repeat)
    coarse = run_member(sc, params)
    diff = {
        "model_error": _difference(World(sc, xi, seed=args.seed), coarse, args.step),
        "finer_grid_only": _difference(
            World(sc, xi, truth=TruthSpec(rain_sigma=0.0), seed=args.seed), coarse, args.step
        ),
    }
    out = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
        "step": args.step,
        "flood_time_s": (args.step + 1) * sc.output_dt_s,
        "build_s": build,
        "difference": diff,
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"canyon, nominal parameters, seed {args.seed}, median of {args.repeat}:")
        for name, s in build.items():
            print(f"  build {name:14s} {s:8.3f} s")
        print(
            f"  model error / coarse member: {build['model_error'] / build['coarse_member']:.1f}x"
        )
        print(f"step {args.step} (t = {out['flood_time_s']:g} s), truth averaged to the map grid:")
        for name, d in diff.items():
            print(
                f"  {name:15s} wet cells {d['wet_cells']:4d}  depth RMS {d['depth_rms_m']:.4f} m"
                f" (of {d['depth_coarse_rms_m']:.4f})  velocity RMS {d['velocity_rms_m_s']:.4f}"
                f" m/s (of {d['velocity_coarse_rms_m_s']:.4f})"
            )
    return out


if __name__ == "__main__":
    main()
