"""A planner's query of one candidate cell: the reduced database against the dense one.

Builds a scenario's database and its reduced form (``swarm ground ensemble
--reduced``'s defaults: 5 cm draft, a margin of one cell, 1 mm quanta), then times
the queries a planner makes per candidate cell at a step, on
:class:`~swarm.sensing.model.VelocitySurrogate` (dense) and
:class:`~swarm.sensing.reduced.ReducedSurrogate`: velocity and Jacobian
(``at``), depth (``depth_at``) and the error SD (``model_sigma``) of one cell,
on cells in the drifter water. The two are timed interleaved, in rounds, and the
median per query is compared (the #19 target: the reduced within 2x of the
dense). It also prints what each surrogate holds in memory.

    python benchmarks/bench_reduced_query.py                    # canyon
    python benchmarks/bench_reduced_query.py --scenario bigtujunga --members 15
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _time(fn, reps: int) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="canyon")
    p.add_argument("--members", type=int, default=20)
    p.add_argument("--order", type=int, default=2)
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--reps", type=int, default=200)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database
    from swarm.pce.database import read_database
    from swarm.pce.reduced import read_reduced
    from swarm.sensing.model import VelocitySurrogate
    from swarm.sensing.reduced import ReducedSurrogate

    with tempfile.TemporaryDirectory() as tmp:
        dense_p, red_p = Path(tmp) / "d.h5", Path(tmp) / "r.h5"
        build_database(
            load_scenario(a.scenario), dense_p, members=a.members, holdout=5, order=a.order,
            progress=not a.json, reduced=red_p,
        )  # fmt: skip
        db, red = read_database(dense_p), read_reduced(red_p)
    dense, reduced = VelocitySurrogate(db), ReducedSurrogate(red)
    step = red.shape[0] // 2
    wet = red.water(step)
    rng = np.random.default_rng(0)
    picks = rng.choice(wet, size=min(64, wet.size), replace=False)
    cells = np.stack([picks // red.grid.nx, picks % red.grid.nx], axis=1)
    xi = np.zeros(len(red.priors))

    def queries(sur):  # type: ignore[no-untyped-def]
        def run() -> None:
            for c in cells:
                sur.at(xi, step, c[None])
                sur.depth_at(xi, step, c[None])
                sur.model_sigma(step, c[None])

        return run

    times: dict[str, list[float]] = {"dense": [], "reduced": []}
    for _ in range(a.rounds):
        for name, sur in (("dense", dense), ("reduced", reduced)):
            times[name].append(_time(queries(sur), max(1, a.reps // len(cells))) / len(cells))
    med = {k: statistics.median(v) for k, v in times.items()}
    held = {
        "dense": dense._coef.nbytes + (dense._depth.nbytes if dense._depth is not None else 0)
        + dense.sigma_model.nbytes + (dense.depth_sigma.nbytes if dense.depth_sigma is not None else 0),
        "reduced": sum(q.nbytes for q in red.q.values()) + red.cells.nbytes
        + sum(np.asarray(e).nbytes for e in red.error_maps.values()),
    }  # fmt: skip
    out = {"scenario": a.scenario, "grid": [red.grid.ny, red.grid.nx], "steps": red.shape[0],
           "kept_fraction": red.kept_fraction, "median_query_s": med,
           "ratio": med["reduced"] / med["dense"], "held_bytes": held,
           "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    if a.json:
        print(json.dumps(out))
    else:
        print(f"{a.scenario} {red.grid.ny}x{red.grid.nx}, {red.shape[0]} steps, drifter water "
              f"{100 * red.kept_fraction:.1f} %; one cell's at + depth_at + model_sigma:")  # fmt: skip
        for k in ("dense", "reduced"):
            print(f"  {k:<8} {1e6 * med[k]:8.1f} us a cell, holds {held[k] / 1e6:8.2f} MB")
        print(f"  reduced / dense: {out['ratio']:.2f}x (target <= 2x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
