"""The ``swarm`` command.

Parses the command line, imports the subcommand's module lazily and runs it.
Every :class:`swarm.errors.SwarmError` (and a bad flag) ends as one line on
stderr and exit code 2; no traceback reaches a user.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm.errors import InputError, SwarmError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"swarm: error: {message}\n")


def _pair(text: str, what: str, kind: type) -> tuple[Any, Any]:
    parts = text.split(",")
    if len(parts) != 2:
        raise InputError(f"{what} must be two comma-separated numbers, got {text!r}")
    try:
        a, b = kind(parts[0]), kind(parts[1])
    except ValueError:
        raise InputError(f"{what} must be two comma-separated numbers, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{what} must be two finite numbers, got {text!r}")
    return a, b


def _map_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--map", default=None, help="flood map GeoTIFF (default: the bundled Florence window)"
    )
    p.add_argument(
        "--layout", default="auto", choices=["auto", "gfd", "sen1floods11", "masks", "mcdwd"]
    )
    p.add_argument(
        "--alpha", type=float, default=0.9, help="flooded weight of eq. 1 (cost 1 - alpha)"
    )
    p.add_argument(
        "--beta", type=float, default=0.3, help="watercourse weight of eq. 1 (cost 1 - beta)"
    )
    p.add_argument(
        "--nodata", choices=["dry", "forbidden"], default="dry", help="how no-data cells count"
    )
    p.add_argument(
        "--class-costs",
        default=None,
        help="cost per class instead of eq. 1, e.g. dry=1,flooded=0.1,water=0.7,nodata=inf",
    )
    p.add_argument("--footprint", type=int, default=1, help="camera footprint side, cells")
    p.add_argument(
        "--mode", choices=["accurate", "fast"], default="accurate", help="Eikonal solver mode"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _sensing_args(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm experiment sensing`` (here: the experiment module is heavy to import)."""
    p.add_argument("--scenario", default="canyon", help="bundled scenario name or TOML file")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--horizon", type=int, default=2)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--truth", choices=("model", "pce"), default="model")
    p.add_argument("--criterion", default="a_opt", help="a_opt (default), d_opt, e_opt or paper")
    p.add_argument(
        "--methods", nargs="+", default=["planned", "paper", "random", "lawnmower", "max_variance"]
    )
    p.add_argument("--order", type=int, default=2, help="PCE order of the database built")
    p.add_argument("--members", type=int, default=40)
    p.add_argument("--database", default=None, help="use this PCE database instead of building")
    p.add_argument(
        "--estimator",
        choices=("pce", "model"),
        default="pce",
        help="pce: Gauss-Newton on the surrogate; model: then refine on the flood model itself",
    )
    p.add_argument("--delta", type=float, default=0.05, help="velocity error bound, m/s")
    p.add_argument("--first-step", type=int, default=None)
    p.add_argument("--starts", default=None, help="start cells 'row,col;row,col'")
    p.add_argument("--min-separation", type=float, default=0.0, help="metres")
    p.add_argument(
        "--retrack",
        type=float,
        default=0.0,
        metavar="M",
        help="re-measure deployed drifters within M metres of a drop (0: off, the paper)",
    )
    p.add_argument(
        "--model-error-scale",
        type=float,
        default=1.0,
        help="multiply the surrogate's per-cell error (its errors are correlated; 4 calibrates "
        "the canyon's posterior)",
    )
    p.add_argument("--workers", type=int, default=2, help="seeds run in parallel threads")
    p.add_argument("--out", default=None, help="folder for table.md, results.json and PNGs")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--no-progress", action="store_true")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarm", description="floodswarm: UAV swarm flood sensing")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    plan = sub.add_parser("plan", help="plan UAV routes")
    plan_sub = plan.add_subparsers(dest="what", required=True, parser_class=_Parser)
    cov = plan_sub.add_parser("coverage", help="continuous-TSP coverage route over a flood map")
    _map_args(cov)
    cov.add_argument("--k", type=int, default=10, help="random flooded checkpoints")
    cov.add_argument("--seed", type=int, default=0)
    g = cov.add_mutually_exclusive_group()
    g.add_argument("--start", default=None, help="departure point LON,LAT (WGS84 degrees)")
    g.add_argument("--start-cell", default=None, help="departure cell ROW,COL")
    cov.add_argument("--altitude", type=float, default=60.0, help="flight altitude over home, m")
    cov.add_argument(
        "--budget-km", type=float, default=None, help="distance budget: orienteering form"
    )
    cov.add_argument(
        "--uavs", type=int, default=1, help="split the checkpoints into N min-max tours"
    )
    cov.add_argument("--out", default="out/coverage", help="output folder")

    ground = sub.add_parser(
        "ground",
        help="the ground-station process (or, with a subcommand, its numerics)",
        description="Without a subcommand: run the ground station on the bus until SIGINT/SIGTERM.",
    )
    from ground_station.process import add_arguments as ground_args

    ground_args(ground)
    ground_sub = ground.add_subparsers(dest="what", required=False, parser_class=_Parser)
    ens = ground_sub.add_parser(
        "ensemble", help="flood ensemble + PCE fit + hold-out check -> coefficient database"
    )
    ens.add_argument(
        "--scenario", default="canyon", help="bundled name (canyon, bigtujunga) or TOML file"
    )
    ens.add_argument("--members", type=int, default=20, help="ensemble members for the fit")
    ens.add_argument("--holdout", type=int, default=10, help="extra members to validate the PCE on")
    ens.add_argument("--order", type=int, default=1, help="Hermite PCE total order")
    ens.add_argument("--seed", type=int, default=0)
    ens.add_argument("--out", default="db.h5", help="database file (HDF5)")
    ens.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ens.add_argument("--no-progress", action="store_true")
    ens.add_argument(
        "--processes",
        type=int,
        default=0,
        help="run members in N worker processes (default: threads, the model releases the GIL)",
    )

    sim = sub.add_parser(
        "sim", help="a whole mission: ground station and agents as processes on loopback"
    )
    from swarm.sim import add_arguments as sim_args

    sim_args(sim)

    world = sub.add_parser("world", help="the simulated world (truth, drifters) on the bus")
    from swarm.world.process import add_arguments as world_args

    world_args(world)

    agent = sub.add_parser("agent", help="one UAV agent process on the bus")
    from agents.process import add_arguments as agent_args

    agent_args(agent)

    keys = sub.add_parser("keys", help="mission keys: CA, node certificates, signing keys")
    keys_sub = keys.add_subparsers(dest="what", required=True, parser_class=_Parser)
    kinit = keys_sub.add_parser("init", help="create a mission's CA, certificates and roster")
    from swarm.security.pki import add_arguments as keys_args

    keys_args(kinit)

    exp = sub.add_parser("experiment", help="reproduce the papers' experiments")
    exp_sub = exp.add_subparsers(dest="what", required=True, parser_class=_Parser)
    ecov = exp_sub.add_parser("coverage", help="Tables 1-2 of the coverage paper")
    _map_args(ecov)
    ecov.add_argument("--k", type=int, nargs="+", default=[3, 10, 20, 50])
    ecov.add_argument("--seeds", type=int, default=20)
    ecov.add_argument(
        "--budget", action="store_true", help="also run budgeted coverage at the K=10 distance"
    )
    ecov.add_argument("--out", default=None, help="folder for table.md and results.json")
    ecov.add_argument("--no-progress", action="store_true")
    esen = exp_sub.add_parser(
        "sensing", help="Figs. 4-5 of the PCE paper: drop planning against baselines"
    )
    _sensing_args(esen)
    return parser


def _join_negative_pairs(argv: Sequence[str]) -> list[str]:
    """``--start -78.1,34.5`` -> ``--start=-78.1,34.5``.

    argparse takes a value starting with ``-`` for a flag unless it looks like
    one negative number; a western longitude pair does not.
    """
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        a = argv[i]
        if a in ("--start", "--start-cell") and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{a}={argv[i + 1]}")
            next(it, None)
        else:
            out.append(a)
    return out


def _logging() -> None:
    """Log lines on stderr for the long-running processes (SWARM_LOG sets the level)."""
    import logging

    logging.basicConfig(
        level=os.environ.get("SWARM_LOG", "WARNING").upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = _build_parser()
    args = parser.parse_args(_join_negative_pairs(sys.argv[1:] if argv is None else argv))
    try:
        if args.command == "plan" and args.what == "coverage":
            from swarm.routing import cli_coverage

            result = cli_coverage.run_plan(args)
        elif args.command == "ground" and args.what == "ensemble":
            result = _ground_ensemble(args)
        elif args.command == "ground" and args.what is None:
            from ground_station import process as ground_process

            _logging()
            result = ground_process.run(args)
        elif args.command == "sim":
            from swarm import sim as sim_module

            result = sim_module.run(args)
        elif args.command == "world":
            from swarm.world import process as world_process

            _logging()
            result = world_process.run(args)
        elif args.command == "agent":
            from agents import process as agent_process

            _logging()
            result = agent_process.run(args)
        elif args.command == "keys" and args.what == "init":
            from swarm.security import pki

            result = pki.run(args)
        elif args.command == "experiment" and args.what == "coverage":
            from swarm.routing import experiment

            result = experiment.run_cli(args)
        elif args.command == "experiment" and args.what == "sensing":
            from swarm.sensing import experiment as sensing_experiment

            result = sensing_experiment.run_cli(args)
        else:  # pragma: no cover - argparse requires a known subcommand
            parser.error("unknown command")
            return 2
    except SwarmError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # a file-system problem (permissions, a file where a folder should be)
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"swarm: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
    if args.command == "agent" and getattr(args, "check", False) and not result["ok"]:
        return 1  # swarm agent --check found something wrong (printed above)
    return 0


def check_out_dir(path: str | Path, what: str = "--out") -> Path:
    """Fail before any work when ``path`` cannot become an output folder."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} {p} exists and is not a folder")
    parent = next((q for q in [p, *p.parents] if q.exists()), Path("."))
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise InputError(f"{what} {p}: cannot create it under {parent} (not a writable folder)")
    return p


def check_out_file(path: str | Path, what: str = "--out") -> Path:
    """Fail before any work when ``path`` cannot be written as a file."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} {p} is a folder; give a file name such as {p / 'db.h5'}")
    if not p.parent.is_dir():
        raise InputError(f"{what} {p}: folder {p.parent} does not exist")
    if not os.access(p.parent, os.W_OK):
        raise InputError(f"{what} {p}: folder {p.parent} is not writable")
    return p


def _fmt(v: Any) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _ground_ensemble(args: argparse.Namespace) -> dict[str, Any]:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database

    check_out_file(args.out)
    scenario = load_scenario(args.scenario)
    if args.processes < 0:
        raise InputError(f"--processes must be >= 0, got {args.processes}")
    executor = None
    if args.processes:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        executor = ProcessPoolExecutor(
            args.processes, mp_context=multiprocessing.get_context("spawn")
        )
    try:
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
    finally:
        if executor is not None:
            executor.shutdown()
    out = rep.as_json()
    if not args.json:
        err = out["holdout_rel_error"]
        print(
            f"scenario {scenario.name}: {rep.members} members (+{rep.holdout} hold-out), "
            f"{rep.grid[0]}x{rep.grid[1]} cells, {rep.steps} steps, order {rep.order}"
        )
        print(f"ensemble {rep.ensemble_s:.2f} s, fit {rep.fit_s:.3f} s, total {rep.total_s:.2f} s")
        if err:
            print(
                "hold-out relative error: velocity "
                f"{_fmt(err['velocity'])} (always-wet {_fmt(out['holdout_always_wet']['velocity'])}, "
                f"wet/dry edge {_fmt(out['holdout_wet_dry_edge']['velocity'])}), depth {_fmt(err['depth'])}"
            )
        print(f"wrote {rep.path} (content sha256 {rep.content_sha256[:16]}...)")
    return out


def class_costs_arg(args: argparse.Namespace) -> Any:
    """The :class:`ClassCosts` of ``--class-costs`` or of ``--alpha/--beta/--nodata``."""
    from swarm.geodesic.cost import ClassCosts

    base = ClassCosts.from_weights(args.alpha, args.beta, nodata=args.nodata)
    if args.class_costs is None:
        return base
    values: dict[str, float] = {}
    for item in args.class_costs.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in ("dry", "flooded", "water", "nodata"):
            raise InputError(
                f"--class-costs: {item!r} is not CLASS=COST with CLASS one of dry, flooded, water, nodata"
            )
        try:
            values[name] = float(value)
        except ValueError:
            raise InputError(
                f"--class-costs: cost of {name!r} must be a number, got {value!r}"
            ) from None
    costs = ClassCosts(**{**base.__dict__, **values})
    costs.check()
    return costs


def load_map_arg(path: str | None, layout: str) -> Any:
    """The flood map of ``--map`` (bundled when None)."""
    from swarm.geodesic.maps import load_bundled_map, load_flood_map

    if path is None:
        return load_bundled_map()
    return load_flood_map(Path(path), layout=layout)  # type: ignore[arg-type]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
