"""How small can a PCE database get before its hold-out error grows? (the #19 design study)

Runs a scenario's ensemble (``--members`` to fit, ``--holdout`` to score; cached in
``--cache`` as .npz), fits the dense Hermite PCE of vx, vy and depth, and scores
reduced forms of its coefficients on the hold-out members:

- **drifter water only**: the coefficients of the cells where some training
  member's depth reaches ``--draft`` at that step (elsewhere a drifter strands,
  and its velocity does not matter), the rest zero;
- **quantised** to a step of 1, 2, 5 or 10 mm (mm/s), as int16, then Zstandard
  (level 19, the better of plain and byte-shuffled);
- **POD**: the truncated SVD of the masked coefficients, weighted by the Hermite
  basis norms (the prior's L2 norm: the optimal rank-r form of the surrogate's
  output), its modes as int16 per mode, Zstandard.

The error is the relative L2 error on the hold-out members' drifter water (depth
>= draft in that member at that step), dense and reduced alike, so a reduced form
is scored on what the planner reads. Sizes are the compressed coefficient bytes
(the mask is printed apart).

    python benchmarks/explore_reduced_database.py --scenario bigtujunga
    python benchmarks/explore_reduced_database.py --scenario canyon --order 1 --json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import zstandard

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

QUANTA = (1e-3, 2e-3, 5e-3, 1e-2)
RANKS = (4, 6, 8, 10, 12)


def _ensemble(a: argparse.Namespace) -> dict[str, np.ndarray]:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import run_member
    from swarm.pce.ensemble import run_ensemble
    from swarm.pce.sampling import Prior, sample_priors

    cache = Path(a.cache) / f"{a.scenario}-m{a.members}-h{a.holdout}-s{a.seed}.npz"
    if cache.exists():
        return dict(np.load(cache))
    sc = load_scenario(a.scenario)
    pri = [Prior(p.name, p.mean, p.std, p.unit) for p in sc.priors]
    params, xi = sample_priors(pri, a.members, seed=a.seed)
    pt, xit = sample_priors(pri, a.holdout, seed=a.seed + 1_000_003, method="random")
    fn = partial(run_member, sc)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(a.threads) as ex:
        tr = run_ensemble(fn, params, executor=ex, progress=not a.json)
        te = run_ensemble(fn, pt, executor=ex, progress=not a.json)
    out = {"xi": xi, "xit": xit, "ensemble_s": np.array(time.perf_counter() - t0)}
    out |= {f"tr_{k}": v for k, v in tr.items()} | {f"te_{k}": v for k, v in te.items()}
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **out)
    return out


def _zstd(q: np.ndarray) -> int:
    raw = np.ascontiguousarray(q).tobytes()
    shuffled = np.frombuffer(raw, np.uint8).reshape(-1, q.itemsize).T.copy().tobytes()
    z = zstandard.ZstdCompressor(level=19)
    return min(len(z.compress(raw)), len(z.compress(shuffled)))


def study(d: dict[str, np.ndarray], scenario: str, order: int, draft: float) -> dict[str, Any]:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.expansion import basis_norms, fit_pce
    from swarm.pce.sampling import Prior

    sc = load_scenario(scenario)
    pri = [Prior(p.name, p.mean, p.std, p.unit) for p in sc.priors]
    wet_tr = (d["tr_depth"] > draft).any(axis=0)  # (T, ny, nx)
    wet_te = d["te_depth"] > draft  # (n, T, ny, nx)
    t = wet_tr.shape[0]
    keep = wet_tr.reshape(t, -1)
    out: dict[str, Any] = {
        "grid": list(wet_tr.shape[1:]), "steps": t, "kept_fraction": float(keep.mean()),
        "mask_bytes": _zstd(np.packbits(keep)), "vars": {},
    }  # fmt: skip
    for v in ("vx", "vy", "depth"):
        pce = fit_pce(d["xi"], d[f"tr_{v}"], order, transform=pri)
        c = np.asarray(pce.coef)
        flat = c.reshape(c.shape[0], t, -1)
        ref = np.where(wet_te, d[f"te_{v}"], 0.0)
        den = float(np.sqrt((ref**2).sum()))

        def err(coef: np.ndarray, pce: Any = pce, ref: np.ndarray = ref, den: float = den) -> float:
            pred = dataclasses.replace(pce, coef=coef.reshape(pce.coef.shape)).evaluate(d["xit"])
            return float(np.sqrt(((np.where(wet_te, pred, 0.0) - ref) ** 2).sum()) / den)

        row: dict[str, Any] = {"terms": int(c.shape[0]), "dense_bytes": int(flat.size * 4),
                               "dense_error": err(flat)}  # fmt: skip
        cm = flat[:, keep]
        for qm in QUANTA:
            q = np.round(cm / qm)
            cr = np.zeros_like(flat)
            cr[:, keep] = q * qm
            row[f"quantum {qm * 1e3:g} mm"] = {"error": err(cr), "bytes": _zstd(q.astype(np.int16))}
        w = np.sqrt(basis_norms(pce.indices))[:, None]
        u, s, vt = np.linalg.svd(w * cm, full_matrices=False)
        for r in (r for r in RANKS if r < c.shape[0]):
            scale = np.abs(vt[:r]).max(axis=1, keepdims=True) / 32767
            q16 = np.round(vt[:r] / scale).astype(np.int16)
            cr = np.zeros_like(flat)
            cr[:, keep] = (u[:, :r] * s[:r]) / w @ (q16 * scale)
            row[f"pod r={r}"] = {"error": err(cr), "bytes": _zstd(q16)}
        out["vars"][v] = row
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="bigtujunga")
    p.add_argument("--members", type=int, default=40)
    p.add_argument("--holdout", type=int, default=10)
    p.add_argument("--order", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--draft", type=float, default=0.05, help="m: the drifters' water")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--cache", default="/tmp/floodswarm-reduced-db")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    res = study(_ensemble(a), a.scenario, a.order, a.draft)
    res |= {"scenario": a.scenario, "order": a.order, "members": a.members,
            "draft_m": a.draft, "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    if a.json:
        print(json.dumps(res))
        return 0
    ny, nx = res["grid"]
    print(f"{a.scenario} {ny}x{nx}, {res['steps']} steps, order {a.order}: drifter water "
          f"{100 * res['kept_fraction']:.1f} % of cells and steps (mask {res['mask_bytes']} B)")  # fmt: skip
    forms = [k for k in next(iter(res["vars"].values())) if k.startswith(("quantum", "pod"))]
    print(f"{'form':<16}" + "".join(f"{v + ' err':>12}{'MB':>8}" for v in res["vars"]))
    print(f"{'dense float32':<16}" + "".join(
        f"{r['dense_error']:12.4f}{r['dense_bytes'] / 1e6:8.2f}" for r in res["vars"].values()))  # fmt: skip
    for f in forms:
        print(f"{f:<16}" + "".join(
            f"{r[f]['error']:12.4f}{r[f]['bytes'] / 1e6:8.3f}" for r in res["vars"].values()))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
