"""Posterior benchmark: the ground's estimator against an ensemble smoother, on the same reads.

Case: the bundled ``canyon`` (50 x 50 cells), a world with model error
(:class:`~swarm.world.TruthSpec`, default) at hidden parameters of seed
``s``; 3 drifters per step for 20 steps from the scenario's sensing start,
dropped at random cells the world floats them in (true depth >= 5 cm); each
read gives velocity (GPS, +-0.05 m/s) and depth (2 cm). The model error is
calibrated on 6 other worlds (:func:`swarm.world.calibrate.calibrate_model_error`).

Estimators, all on the same reads and the same model-error covariance:

``posterior``
    :func:`swarm.sensing.posterior.update_posterior`, updated step by step as
    the ground does (local re-fits around each posterior, 2k + 1 = 9 runs a
    fit); reported: its wall time per update (median over the mission's 20
    updates, the last one with 60 reads), and the final error.
``es-mda``
    The anchor: an ensemble smoother with multiple data assimilation
    (Emerick and Reynolds 2013), the field's standard for parameter
    estimation on a flood model (Jafarzadegan et al. 2021 use its EnKF
    sibling), ``--members`` members, 4 assimilations with inflation 4, on all
    60 reads at once; its cost is 4 x members model runs.
``lm-fd``
    The previous round's estimator: Levenberg-Marquardt with forward
    differences of the model (:func:`swarm.sensing.inverse.refine_on_model`),
    velocity reads only (it has no depth), independent errors.

Reported per seed and as medians over seeds: the final parameter RMSE
against the truth (prior SDs), the share of the truth inside each 90 %
interval, and wall seconds; the ratio ES-MDA / posterior of RMSE and time.

Run: ``python benchmarks/bench_posterior.py [--seeds 5] [--members 40] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from typing import Any

import numpy as np

from swarm.flood import load_scenario
from swarm.pce.build import scenario_grid
from swarm.sensing.inverse import Observations, flood_model_at, refine_on_model
from swarm.sensing.posterior import (
    CI90_Z,
    ModelError,
    Reads,
    fields_function,
    prior_posterior,
    update_posterior,
)
from swarm.world import TruthSpec, World
from swarm.world.calibrate import calibrate_model_error
from swarm.world.model import hidden_parameters

STEPS, AGENTS, DRAFT = 20, 3, 0.05


def _reads(sc: Any, seed: int) -> tuple[Reads, np.ndarray, World]:
    """The mission's reads of seed ``seed``: random wet drops, read at each step's end."""
    grid = scenario_grid(sc)
    k = len(sc.priors)
    xi = hidden_parameters(seed, k)
    first = sc.sensing_first_step
    world = World(sc, xi, truth=TruthSpec(), first_step=first, seed=seed)
    rng = np.random.default_rng([seed, 5])
    rows = []
    for s in range(STEPS):
        t1 = (s + 1) * world.step_s
        t0 = t1 - 60.0
        got = 0
        while got < AGENTS:
            x, y = rng.uniform(0, grid.extent_m[0]), rng.uniform(0, grid.extent_m[1])
            if world.depth_at(t0, x, y) < DRAFT:
                continue
            did = f"d{s}-{got}"
            world.drop(did, "u", x, y, t0)
            r = world.read(did, t1, 10.0)
            got += 1
            if not grid.contains_m(r.x_m, r.y_m):
                continue
            vel = (np.nan, np.nan) if r.stranded else r.velocity
            fr, fc = grid.fractional_cell(r.x_m, r.y_m)
            rows.append((first + s, (fr, fc), (r.x_m, r.y_m), world.flood_time(t1), vel,
                         r.depth_m))  # fmt: skip
    c = list(zip(*rows, strict=True))
    reads = Reads.build(c[0], np.array(c[1]), np.array(c[2]), c[3], np.array(c[4]), 0.05,
                        c[5], 0.02)  # fmt: skip
    return reads, xi, world


def _es_mda(
    reads: Reads, fields: Any, me: ModelError, k: int, members: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """ES-MDA: 4 assimilations of all reads, inflation 4 each (sum of 1/alpha = 1)."""
    from swarm.sensing.inverse import bilinear_stencil

    idx, kind, y, sd, _ = reads.stacked()
    ms = me.sd(kind, y, reads.steps[idx], reads.pos[idx])
    r = me.covariance(kind, reads.xy_m[idx], reads.time_s[idx], ms)
    r[np.diag_indices_from(r)] += sd * sd
    rng = np.random.default_rng([seed, 17])
    ens = rng.standard_normal((members, k))

    def predict(x: np.ndarray) -> np.ndarray:
        f = fields(x)  # (n, T, ny, nx, 3)
        ny, nx = f.shape[2:4]
        corners, w = bilinear_stencil(reads.pos[idx], ny, nx)
        st = reads.steps[idx][:, None]
        return np.stack([(w * fi[st, corners[..., 0], corners[..., 1], kind[:, None]]).sum(1)
                         for fi in f])  # fmt: skip

    chol = np.linalg.cholesky(4.0 * r)
    for _ in range(4):
        d = predict(ens)  # (members, n)
        xa, da = ens - ens.mean(0), d - d.mean(0)
        cxd = xa.T @ da / (members - 1)
        cdd = da.T @ da / (members - 1)
        pert = y[None] + (chol @ rng.standard_normal((len(y), members))).T
        gain = np.linalg.solve(cdd + 4.0 * r, cxd.T).T
        ens = ens + (pert - d) @ gain.T
    return ens.mean(0), np.cov(ens.T)


def _score(mean: np.ndarray, cov: np.ndarray, xi: np.ndarray) -> dict[str, float]:
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    hit = (mean - CI90_Z * sd <= xi) & (xi <= mean + CI90_Z * sd)
    return {"rmse": float(np.sqrt(np.mean((mean - xi) ** 2))), "ci90_hits": int(hit.sum())}


def run(seeds: int, members: int) -> dict[str, Any]:
    import dataclasses

    sc = load_scenario("canyon")
    sc = dataclasses.replace(sc, duration_s=(sc.sensing_first_step + STEPS) * sc.output_dt_s)
    k = len(sc.priors)
    fields1 = fields_function(sc, workers=1)
    fields2 = fields_function(sc, workers=2)
    me, _ = calibrate_model_error(sc, fields1, first=sc.sensing_first_step, steps=STEPS,
                                  seeds=range(100_000, 100_006))  # fmt: skip
    out: list[dict[str, Any]] = []
    for seed in range(seeds):
        reads, xi, _ = _reads(sc, seed)
        post = prior_posterior(fields2, k)
        times = []
        for s in range(STEPS):
            sub = np.nonzero(reads.steps <= sc.sensing_first_step + s)[0]
            part = Reads.build(reads.steps[sub], reads.pos[sub], reads.xy_m[sub],
                               reads.time_s[sub], reads.velocity[sub], reads.velocity_bound[sub],
                               reads.depth[sub], reads.depth_sd[sub])  # fmt: skip
            t0 = time.perf_counter()
            post = update_posterior(part, fields2, me, post)
            times.append(time.perf_counter() - t0)
        rec: dict[str, Any] = {"seed": seed, "reads": reads.m,
                               "posterior": {**_score(post.mean, post.cov, xi),
                                             "update_s_median": statistics.median(times),
                                             "update_s_total": sum(times)}}  # fmt: skip
        t0 = time.perf_counter()
        m, c = _es_mda(reads, fields2, me, k, members, seed)
        rec["es-mda"] = {**_score(m, c, xi), "seconds": time.perf_counter() - t0,
                         "runs": 4 * members}  # fmt: skip
        ok = np.isfinite(reads.velocity[:, 0])
        obs = Observations.build(reads.steps[ok], np.rint(reads.pos[ok]).astype(int),
                                 reads.velocity[ok], 0.05, pos=reads.pos[ok])  # fmt: skip
        t0 = time.perf_counter()
        est = refine_on_model(flood_model_at(sc, obs), obs, [np.zeros(k)])
        rec["lm-fd"] = {**_score(est.xi, est.cov, xi), "seconds": time.perf_counter() - t0}
        out.append(rec)
    med = {
        name: {key: statistics.median(r[name][key] for r in out)
               for key in out[0][name] if key != "runs"}
        for name in ("posterior", "es-mda", "lm-fd")
    }  # fmt: skip
    for name in med:
        med[name]["ci90_coverage"] = sum(r[name]["ci90_hits"] for r in out) / (k * len(out))
    return {
        "machine": platform.processor() or platform.machine(),
        "seeds": seeds,
        "members": members,
        "model_error": {k: v for k, v in dataclasses.asdict(me).items() if k != "sd_map"},
        "records": out,
        "medians": med,
        "rmse_ratio_es_mda_over_posterior": med["es-mda"]["rmse"] / med["posterior"]["rmse"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--members", type=int, default=40)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    res = run(a.seeds, a.members)
    if a.json:
        print(json.dumps(res, indent=2))
        return
    m = res["medians"]
    print(f"canyon, model-error world, {STEPS} steps x {AGENTS} reads, {a.seeds} seeds (medians)")
    p = m["posterior"]
    print(
        f"posterior  RMSE {p['rmse']:.3f}  90% coverage {p['ci90_coverage']:.0%}  "
        f"update {p['update_s_median']:.2f} s (median), {p['update_s_total']:.1f} s a mission"
    )
    e = m["es-mda"]
    print(
        f"ES-MDA     RMSE {e['rmse']:.3f}  90% coverage {e['ci90_coverage']:.0%}  "
        f"{e['seconds']:.1f} s ({4 * a.members} runs, once at the end)"
    )
    lm = m["lm-fd"]
    print(
        f"LM-FD      RMSE {lm['rmse']:.3f}  90% coverage {lm['ci90_coverage']:.0%}  "
        f"{lm['seconds']:.1f} s (velocity only, the previous round's)"
    )
    print(f"RMSE ratio ES-MDA / posterior: {res['rmse_ratio_es_mda_over_posterior']:.2f}")


if __name__ == "__main__":
    main()
