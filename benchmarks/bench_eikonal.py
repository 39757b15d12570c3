"""Eikonal benchmark: floodswarm fast sweeping against scikit-fmm, in one run.

Cases (2 cores; medians of --repeat runs):

1. flood cost map 1024 x 1024 (the bundled Florence window, eq. 1, each cell
   split 2 x 2), one source in a flooded cell: time per field and mean
   relative error against refined references (cost split R x R, R odd so the
   coarse cell centres are fine cell centres; R = 5 by default), computed by
   both our accurate mode and scikit-fmm order 2 at R x, so the verdict does
   not rest on one solver's reference;
2. constant speed 1024 x 1024, point source: mean relative error against the
   exact distance (scikit-fmm order 2 with exact distances near the source,
   as the anchor);
3. all 51 fields of a K = 50 problem on the bundled 512 x 512 map, parallel
   threads.

Needs the ``bench`` extra (scikit-fmm). Run:
``python benchmarks/bench_eikonal.py [--json] [--refine 5] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def _timed(fn, repeat):  # type: ignore[no-untyped-def]
    ts = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, statistics.median(ts)


def main() -> None:
    import skfmm

    from swarm.geodesic import build_cost_map, load_bundled_map, solve_eikonal
    from swarm.routing.coverage import sample_checkpoints

    ap = argparse.ArgumentParser()
    ap.add_argument("--refine", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.refine % 2 == 0:
        raise SystemExit("--refine must be odd (cell centres must coincide)")
    fm = load_bundled_map()
    m512 = build_cost_map(fm.flooded, fm.water, fm.nodata)
    cost = np.kron(m512, np.ones((2, 2)))
    n = cost.shape[0]
    fl = np.kron(fm.flooded, np.ones((2, 2), dtype=bool))
    cells = np.argwhere(fl)
    src = cells[np.random.default_rng(1).integers(len(cells))]
    # warm up the JIT
    solve_eikonal(cost[:64, :64], [[3, 3], [9, 9]])
    solve_eikonal(cost[:64, :64], [[3, 3]], mode="fast")

    res: dict[str, object] = {"grid": [n, n], "source": [int(src[0]), int(src[1])]}
    ours, t_acc = _timed(lambda: solve_eikonal(cost, [src], mode="accurate"), args.repeat)
    fast, t_fast = _timed(lambda: solve_eikonal(cost, [src], mode="fast"), args.repeat)
    phi = np.ones((n, n))
    phi[src[0], src[1]] = 0.0
    sk2, t_sk2 = _timed(
        lambda: np.asarray(skfmm.travel_time(phi, 1.0 / cost, dx=1.0, order=2)), args.repeat
    )
    sk1, t_sk1 = _timed(
        lambda: np.asarray(skfmm.travel_time(phi, 1.0 / cost, dx=1.0, order=1)), args.repeat
    )
    # batch throughput: 8 sources over 2 threads
    srcs = cells[np.random.default_rng(2).integers(len(cells), size=8)]
    _, t_batch = _timed(lambda: solve_eikonal(cost, srcs, mode="accurate"), 1)

    r = args.refine
    o = (r - 1) // 2
    fine = np.kron(cost, np.ones((r, r)))
    sf = src * r + o
    ref_ours = solve_eikonal(fine, [sf], spacing=(1.0 / r, 1.0 / r)).u[0][o::r, o::r]
    phif = np.ones(fine.shape)
    phif[sf[0], sf[1]] = 0.0
    ref_sk = np.asarray(skfmm.travel_time(phif, 1.0 / fine, dx=1.0 / r, order=2))[o::r, o::r]
    del fine, phif
    mask = np.ones((n, n), dtype=bool)
    mask[src[0], src[1]] = False

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.mean(np.abs(a[mask] - b[mask]) / b[mask]))

    res["flood_1024"] = {
        "refine": r,
        "refs_disagree": rel(ref_ours, ref_sk),
        "time_s": {
            "ours_accurate": t_acc,
            "ours_fast": t_fast,
            "ours_accurate_batch_per_field_2threads": t_batch / len(srcs),
            "skfmm_order2": t_sk2,
            "skfmm_order1": t_sk1,
        },
        "rounds": float(ours.rounds[0]),
        "error_vs_ref_ours": {
            "ours_accurate": rel(ours.u[0], ref_ours),
            "ours_fast": rel(fast.u[0], ref_ours),
            "skfmm_order2": rel(sk2, ref_ours),
            "skfmm_order1": rel(sk1, ref_ours),
        },
        "error_vs_ref_skfmm": {
            "ours_accurate": rel(ours.u[0], ref_sk),
            "ours_fast": rel(fast.u[0], ref_sk),
            "skfmm_order2": rel(sk2, ref_sk),
            "skfmm_order1": rel(sk1, ref_sk),
        },
        "speedup_vs_skfmm2": {
            "single": t_sk2 / t_acc,
            "batch_2threads": t_sk2 / (t_batch / len(srcs)),
        },
    }

    # constant speed, point source
    ones = np.ones((n, n))
    c0 = (400.0, 600.0)
    ii, jj = np.mgrid[0:n, 0:n]
    exact = np.hypot(ii - c0[0], jj - c0[1])
    m2 = exact > 0
    uc, t_c = _timed(lambda: solve_eikonal(ones, [c0]), 1)
    phic = exact - 0.5  # zero level at half a cell; shifts distances by 0.5
    skc = np.asarray(skfmm.distance(phic, dx=1.0, order=2)) + 0.5
    res["constant_1024"] = {
        "ours_accurate": float(np.mean(np.abs(uc.u[0][m2] - exact[m2]) / exact[m2])),
        "skfmm_order2_exact_init": float(np.mean(np.abs(skc[m2] - exact[m2]) / exact[m2])),
        "ours_time_s": t_c,
    }

    # 51 fields of a K = 50 problem on the bundled map
    cps = sample_checkpoints(fm, 50, seed=0)
    pts = np.vstack([[256, 256], cps]).astype(float)
    e51, t51 = _timed(lambda: solve_eikonal(m512, pts, spacing=fm.cell_size_m), 1)
    res["k50_fields_512"] = {"fields": 51, "wall_s": t51, "max_rounds": float(e51.rounds.max())}

    if args.json:
        print(json.dumps(res, indent=2))
        return
    f = res["flood_1024"]
    assert isinstance(f, dict)
    print(
        f"flood map {n}x{n}, source {res['source']}, references at {r}x (ours vs skfmm refs differ {f['refs_disagree']:.2e})"
    )
    print(f"{'solver':<26}{'time/field s':>14}{'err vs our ref':>16}{'err vs skfmm ref':>18}")
    for key, tk in (
        ("ours_accurate", "ours_accurate"),
        ("ours_fast", "ours_fast"),
        ("skfmm_order2", "skfmm_order2"),
        ("skfmm_order1", "skfmm_order1"),
    ):
        print(
            f"{key:<26}{f['time_s'][tk]:>14.3f}{f['error_vs_ref_ours'][key]:>16.2e}{f['error_vs_ref_skfmm'][key]:>18.2e}"
        )
    print(
        f"ours accurate, 8 sources on 2 threads: {f['time_s']['ours_accurate_batch_per_field_2threads']:.3f} s/field"
    )
    sp = f["speedup_vs_skfmm2"]
    print(
        f"speed-up vs skfmm order 2: {sp['single']:.2f}x single field, {sp['batch_2threads']:.2f}x per field in a batch"
    )
    c = res["constant_1024"]
    assert isinstance(c, dict)
    print(
        f"constant speed {n}^2: mean rel. error ours {c['ours_accurate']:.2e}, skfmm o2 (exact init) {c['skfmm_order2_exact_init']:.2e}"
    )
    k = res["k50_fields_512"]
    assert isinstance(k, dict)
    print(f"K=50 on the bundled 512^2 map: 51 fields in {k['wall_s']:.2f} s")


if __name__ == "__main__":
    main()
