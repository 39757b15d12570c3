"""``swarm ground ensemble``: flood ensemble, PCE fit and hold-out check into a database."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Any

from swarm.app.args import check_out_file
from swarm.errors import InputError

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm ground ensemble``."""
    p.add_argument(
        "--scenario", default="canyon", help="bundled name (canyon, bigtujunga) or TOML file"
    )
    p.add_argument("--members", type=int, default=20, help="ensemble members for the fit")
    p.add_argument("--holdout", type=int, default=10, help="extra members to validate the PCE on")
    p.add_argument("--order", type=int, default=1, help="Hermite PCE total order")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="db.h5", help="database file (HDF5)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--processes",
        type=int,
        default=0,
        help="run members in N worker processes (default: threads, the model releases the GIL)",
    )
    p.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run members on the workers of this Dask scheduler (pip install 'floodswarm[cluster]')",
    )
    p.add_argument(
        "--reduced", metavar="FILE", default=None,
        help="also write the reduced database (drifter water only, quantised) for the UAVs",
    )  # fmt: skip
    p.add_argument(
        "--draft", type=float, default=0.05, metavar="M",
        help="the drifters' draft, m: the water the reduced database keeps (default 0.05)",
    )  # fmt: skip
    p.add_argument(
        "--margin", type=int, default=1, metavar="CELLS",
        help="cells of margin around the training members' drifter water (default 1)",
    )  # fmt: skip
    p.add_argument(
        "--quantum-mm", type=float, default=1.0, metavar="MM",
        help="the reduced database's step, mm (depth) and mm/s (velocity) (default 1)",
    )  # fmt: skip
    p.add_argument(
        "--memory-gb", type=float, default=4.0, metavar="GB",
        help="keep the members' outputs in memory up to this size, else in a scratch file"
        " (default 4)",
    )  # fmt: skip
    p.add_argument(
        "--scratch-dir", metavar="DIR", default=None,
        help="where members past --memory-gb go (default: $TMPDIR or /tmp; removed after)",
    )  # fmt: skip
    p.add_argument(
        "--keep-members", metavar="DIR", default=None,
        help="write the members' outputs to DIR/train.h5 and DIR/holdout.h5 and keep them",
    )  # fmt: skip
    p.add_argument(
        "--scheduler-timeout", type=float, default=10.0, metavar="S",
        help="seconds to wait for the scheduler to answer (and 6x that for a first worker)",
    )  # fmt: skip


def _fmt(v: Any) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def run(args: argparse.Namespace) -> dict[str, Any]:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database
    from swarm.pce.cluster import ensemble_executor

    check_out_file(args.out)
    if args.reduced is not None:
        check_out_file(args.reduced)
        if Path(args.reduced).resolve() == Path(args.out).resolve():
            raise InputError(f"--reduced {args.reduced}: the same file as --out")
        if not args.draft > 0:
            raise InputError(f"--draft must be > 0, got {args.draft}")
        if args.margin < 0:
            raise InputError(f"--margin must be >= 0, got {args.margin}")
        if not (math.isfinite(args.quantum_mm) and args.quantum_mm > 0):
            raise InputError(f"--quantum-mm must be > 0 and finite, got {args.quantum_mm}")
    if not (math.isfinite(args.memory_gb) and args.memory_gb > 0):
        raise InputError(f"--memory-gb must be > 0 and finite, got {args.memory_gb}")
    if args.scratch_dir is not None and not Path(args.scratch_dir).is_dir():
        raise InputError(f"--scratch-dir {args.scratch_dir}: not a folder")
    scenario = load_scenario(args.scenario)
    if args.processes < 0:
        raise InputError(f"--processes must be >= 0, got {args.processes}")
    if not args.scheduler_timeout > 0:
        raise InputError(f"--scheduler-timeout must be > 0, got {args.scheduler_timeout}")
    with ensemble_executor(
        args.scheduler,
        processes=args.processes,
        threads=max(1, min(os.cpu_count() or 1, args.members)),
        timeout_s=args.scheduler_timeout,
        workers_timeout_s=6 * args.scheduler_timeout,
    ) as executor:
        rep = build_database(
            scenario,
            Path(args.out),
            members=args.members,
            holdout=args.holdout,
            order=args.order,
            seed=args.seed,
            executor=executor,
            progress=not (args.no_progress or args.json),
            reduced=args.reduced,
            draft_m=args.draft,
            margin_cells=args.margin,
            quanta={v: args.quantum_mm / 1000 for v in ("vx", "vy", "depth")},
            memory_limit_bytes=int(args.memory_gb * 2**30),
            keep_members=args.keep_members,
            scratch_dir=args.scratch_dir,
        )
    out = rep.as_json()
    out["executor"] = (
        f"dask {args.scheduler}"
        if args.scheduler
        else f"{args.processes} processes"
        if args.processes
        else "threads"
    )
    if not args.json:
        err = out["holdout_rel_error"]
        print(
            f"scenario {scenario.name}: {rep.members} members (+{rep.holdout} hold-out), "
            f"{rep.grid[0]}x{rep.grid[1]} cells, {rep.steps} steps, order {rep.order}"
        )
        print(
            f"ensemble {rep.ensemble_s:.2f} s ({out['executor']}), fit {rep.fit_s:.3f} s, total {rep.total_s:.2f} s"
            + (" (members' outputs on disk)" if rep.members_on_disk else "")
        )
        if err:
            print(
                "hold-out relative error: velocity "
                f"{_fmt(err['velocity'])} (always-wet {_fmt(out['holdout_always_wet']['velocity'])}, "
                f"wet/dry edge {_fmt(out['holdout_wet_dry_edge']['velocity'])}), depth {_fmt(err['depth'])}"
            )
        _print_reduced(out.get("reduced"))
        print(
            f"wrote {rep.path} (content sha256 {rep.content_sha256[:16]}...,"
            f" data sha256 {rep.data_sha256[:16]}...)"
        )
    return out


def _print_reduced(red: dict[str, Any] | None) -> None:
    if red is None:
        return
    print(
        f"reduced {red['path']}: {red['bytes'] / 1e6:.2f} MB (dense {red['dense_bytes'] / 1e6:.2f}"
        f" MB), drifter water {100 * red['kept_fraction']:.1f} % of cells and steps"
    )
    err = red.get("holdout_water_error")
    if err:
        print(
            "hold-out error on drifter water, dense -> reduced: "
            + ", ".join(
                f"{v} {_fmt(err['dense'][v])} -> {_fmt(err['reduced'][v])}" for v in err["dense"]
            )
        )
