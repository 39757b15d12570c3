"""The reduced database of a built dense one, at several quanta: file size against hold-out error.

Reads a dense database and the members its build kept (``swarm ground ensemble
--keep-members DIR``: ``DIR/train.h5`` for the drifter water, ``DIR/holdout.h5`` to
score), then for each quantum writes the reduced database (``swarm.pce.reduced``, the
real file, so its size is the bytes an agent downloads) and scores it and the dense
one on the hold-out members' own drifter water (``score_reduction_blocks``, the same
score ``swarm ground ensemble --reduced`` prints). No ensemble runs: on the whole
catchment this is minutes where the ensemble was most of an hour.

A quantum is one value in mm (and mm/s) for all three variables, or three,
``VX:VY:DEPTH``::

    python benchmarks/sweep_reduced_quanta.py --database db.h5 --members members \\
        --quanta 1 2 5 2:2:5 --margin 1 --out-dir reduced --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET_BYTES = 25e6  # issue #19: the catchment's reduced database
TARGET_INCREASE = 0.01  # and its hold-out error at most 1 point above the dense one


def _quanta(text: str) -> dict[str, float]:
    parts = [float(x) / 1000 for x in text.split(":")]
    if len(parts) == 1:
        parts *= 3
    if len(parts) != 3 or not all(q > 0 for q in parts):
        raise SystemExit(f"sweep: bad quantum {text!r}: one value or VX:VY:DEPTH, in mm, > 0")
    return dict(zip(("vx", "vy", "depth"), parts, strict=True))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--database", required=True, help="the dense database (HDF5)")
    p.add_argument("--members", required=True, help="the build's --keep-members folder")
    p.add_argument("--quanta", nargs="+", default=["1", "2", "5"], help="mm, or VX:VY:DEPTH")
    p.add_argument("--draft", type=float, default=0.05, help="m (default 0.05)")
    p.add_argument("--margin", type=int, default=1, help="cells (default 1)")
    p.add_argument("--out-dir", default="reduced-sweep", help="where the reduced files go")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()

    from swarm.pce.blockfit import drifter_water_of, score_reduction_blocks
    from swarm.pce.database import read_database
    from swarm.pce.members import MemberStore
    from swarm.pce.reduced import ReducedDatabase, grow_water, write_reduced

    t0 = time.perf_counter()
    db = read_database(a.database)
    coef = {v: np.asarray(c, dtype=np.float32) for v, c in db.coef.items()}
    train = MemberStore.open(Path(a.members) / "train.h5")
    test = MemberStore.open(Path(a.members) / "holdout.h5")
    try:
        water = grow_water(drifter_water_of(train, a.draft), a.margin)
        t_read = time.perf_counter() - t0
        out = Path(a.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        rows = []
        for text in a.quanta:
            quanta = _quanta(text)
            t1 = time.perf_counter()
            red = ReducedDatabase.from_dense(
                db, water, draft_m=a.draft, quanta=quanta, source_data_sha256=db.data_sha256
            )
            path = out / f"reduced-q{text.replace(':', '-')}.h5"
            write_reduced(path, red)
            score = score_reduction_blocks(
                coef, db.indices, water, quanta, test, test.meta["xi"], a.draft
            )
            size = path.stat().st_size
            rows.append({
                "quanta_mm": {v: q * 1000 for v, q in quanta.items()}, "path": str(path),
                "bytes": size, "kept_fraction": red.kept_fraction,
                "dense": score.dense, "reduced": score.reduced,
                "worst_increase": score.worst_increase(), "seconds": time.perf_counter() - t1,
                "met": bool(size <= TARGET_BYTES and score.worst_increase() <= TARGET_INCREASE),
            })  # fmt: skip
    finally:
        train.close()
        test.close()
    res = {
        "database": a.database, "dense_bytes": Path(a.database).stat().st_size,
        "grid": [db.grid.ny, db.grid.nx], "steps": int(db.times_s.size), "order": db.order,
        "members": db.members, "holdout": test.n, "draft_m": a.draft, "margin_cells": a.margin,
        "read_s": t_read, "target_bytes": TARGET_BYTES, "target_increase": TARGET_INCREASE,
        "rows": rows,
    }  # fmt: skip
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(
        f"{a.database}: {res['dense_bytes'] / 1e6:.1f} MB dense, {db.grid.ny}x{db.grid.nx} cells, "
        f"{res['steps']} steps, order {db.order}; {test.n} hold-out members; drifter water "
        f"{100 * rows[0]['kept_fraction']:.2f} % (margin {a.margin})"
        if rows
        else ""
    )
    print("quanta mm (vx:vy:depth) | MB | vx dense -> reduced | vy | depth | worst + | met")
    for r in rows:
        q = ":".join(f"{x:g}" for x in r["quanta_mm"].values())
        errs = " | ".join(f"{r['dense'][v]:.4f} -> {r['reduced'][v]:.4f}" for v in r["dense"])
        print(f"{q} | {r['bytes'] / 1e6:.2f} | {errs} | {r['worst_increase']:+.4f} | {r['met']}")
    print(f"targets: <= {TARGET_BYTES / 1e6:g} MB, at most +{TARGET_INCREASE} over the dense error")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
