"""``swarm ground ensemble``: flood ensemble, PCE fit and hold-out check into a database."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from swarm.app.args import check_out_file
from swarm.errors import InputError

__all__ = ["run"]


def _fmt(v: Any) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def run(args: argparse.Namespace) -> dict[str, Any]:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database
    from swarm.pce.cluster import ensemble_executor

    check_out_file(args.out)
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
        )
        if err:
            print(
                "hold-out relative error: velocity "
                f"{_fmt(err['velocity'])} (always-wet {_fmt(out['holdout_always_wet']['velocity'])}, "
                f"wet/dry edge {_fmt(out['holdout_wet_dry_edge']['velocity'])}), depth {_fmt(err['depth'])}"
            )
        print(
            f"wrote {rep.path} (content sha256 {rep.content_sha256[:16]}...,"
            f" data sha256 {rep.data_sha256[:16]}...)"
        )
    return out
