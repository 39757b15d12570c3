"""The ``swarm`` command.

Parses the command line, sets up logging, imports the subcommand's module
lazily and runs it. Conventions of every subcommand:

- ``swarm --version`` prints the installed distribution's version;
- ``-v`` / ``--verbose`` logs at INFO (``-vv``: DEBUG), ``-q`` / ``--quiet`` at
  ERROR, given before or after the subcommand. They beat ``SWARM_LOG`` and an
  agent's ``[log] level``, and reach the processes ``swarm sim`` starts (they
  are passed on as ``SWARM_LOG``). Without them the level is ``SWARM_LOG``'s, or
  WARNING;
- ``--help`` shows each option's default where it has one;
- exit codes (:func:`swarm.errors.exit_code`): 0 done; **2, a usage error**: a
  bad flag or flag value (argparse), a bad input file named on the command line
  or in a settings file, a bad setting (every :class:`swarm.errors.InputError`:
  ``BusConfigError``, ``AgentConfigError``, ``MapError``, ``KeysError``,
  ``DatabaseFileError``, ...); **1, a runtime error**: the input was accepted
  and the work failed (every other :class:`swarm.errors.SwarmError`: ``SimError``,
  ``InfeasibleError``, ``VehicleError``, ``StoreError``, ``BusError``, ...), a
  file-system error while working (``OSError``), or ``swarm agent --check``
  finding something wrong (2 when that is the settings); 130: interrupted (Ctrl-C, SIGTERM during ``swarm sim``).

Every error ends as one line on stderr (``swarm: error: ...``); no traceback
reaches a user.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

from swarm.app.args import add_map_arguments, add_sensing_arguments
from swarm.errors import InputError, SwarmError, exit_code

__all__ = ["main"]


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Descriptions as written; ``(default: X)`` after an option's help where X means something.

    Not for defaults of None or False (a flag that is off, a setting that is unset: the
    help says what happens then) nor where the help already speaks of its default. An
    option without help gets a line with its default.
    """

    @staticmethod
    def _shows_default(action: argparse.Action) -> bool:
        d = action.default
        return not (
            d is None
            or d is False
            or d is argparse.SUPPRESS
            or d == []
            or isinstance(action, argparse._StoreConstAction | argparse._HelpAction)
            or not (action.option_strings or action.nargs in (argparse.OPTIONAL, "*"))
        )

    def _format_action(self, action: argparse.Action) -> str:
        if action.help is None and self._shows_default(action):
            action = copy.copy(action)
            action.help = "default: %(default)s"
        return super()._format_action(action)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not text or "default" in text or not self._shows_default(action):
            return action.help
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """Every parser of ``swarm``: one-line errors (exit 2), defaults in the help, -v/-q."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)
        # on every (sub)command, so `swarm agent -v` works as `swarm -v agent`; SUPPRESS:
        # a subcommand's parser does not reset what the command's own parser counted
        loud = self.add_mutually_exclusive_group()
        loud.add_argument(
            "-v", "--verbose", action="count", default=argparse.SUPPRESS,
            help="log more: INFO (-vv: DEBUG), here and in the processes it starts",
        )  # fmt: skip
        loud.add_argument(
            "-q", "--quiet", action="count", default=argparse.SUPPRESS,
            help="log errors only",
        )  # fmt: skip

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"swarm: error: {message}\n")


def _version() -> str:
    """The installed distribution's version (importlib.metadata)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("floodswarm")
    except PackageNotFoundError:
        return "unknown (floodswarm is not installed; pip install -e .)"


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarm", description="floodswarm: UAV swarm flood sensing")
    parser.add_argument("--version", action="version", version=f"swarm {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    plan = sub.add_parser("plan", help="plan UAV routes")
    plan_sub = plan.add_subparsers(dest="what", required=True, parser_class=_Parser)
    cov = plan_sub.add_parser("coverage", help="continuous-TSP coverage route over a flood map")
    add_map_arguments(cov)
    from swarm.app.inputs import add_checkpoint_arguments

    add_checkpoint_arguments(cov)
    cov.add_argument("--seed", type=int, default=0)
    g = cov.add_mutually_exclusive_group()
    g.add_argument("--start", default=None, help="departure point LON,LAT (WGS84 degrees)")
    g.add_argument("--start-cell", default=None, help="departure cell ROW,COL")
    cov.add_argument(
        "--altitude", type=float, default=60.0,
        help="flight altitude, m: over home, or over the terrain (see --alt-frame)",
    )  # fmt: skip
    cov.add_argument(
        "--budget-km", type=float, default=None, help="distance budget: orienteering form"
    )
    cov.add_argument(
        "--uavs", type=int, default=1, help="split the checkpoints into N min-max tours"
    )
    cov.add_argument("--out", default="out/coverage", help="output folder")
    from swarm.app.mission_files import add_arguments as mission_args

    mission_args(cov)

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
    from swarm.app.ensemble import add_arguments as ensemble_args

    ensemble_args(ens)

    exp_ = ground_sub.add_parser(
        "export", help="the store's estimate and events as NetCDF (CF), COG and GeoPackage"
    )
    from ground_station.export import add_arguments as export_args

    export_args(exp_)

    sim = sub.add_parser(
        "sim", help="a whole mission: ground station and agents as processes on loopback"
    )
    from swarm.app.sim import add_arguments as sim_args

    sim_args(sim)

    world = sub.add_parser("world", help="the simulated world (truth, drifters) on the bus")
    from swarm.app.world import add_arguments as world_args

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
    add_map_arguments(ecov)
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
    add_sensing_arguments(esen)
    return parser


_PAIR_FLAGS = ("--start", "--start-cell", "--rally")


def _join_negative_pairs(argv: Sequence[str]) -> list[str]:
    """``--start -78.1,34.5`` -> ``--start=-78.1,34.5`` (also ``--start-cell``, ``--rally``).

    argparse takes a value starting with ``-`` for a flag unless it looks like
    one negative number; a western longitude pair does not.
    """
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        a = argv[i]
        if a in _PAIR_FLAGS and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{a}={argv[i + 1]}")
            next(it, None)
        else:
            out.append(a)
    return out


_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


def _logging(args: argparse.Namespace) -> None:
    """Log lines on stderr at the level of -v/-q, else SWARM_LOG, else WARNING.

    -v/-q are exported as SWARM_LOG, so the processes this one starts log at the same
    level (and an agent's ``[log] level`` yields to them).
    """
    import logging

    loud = getattr(args, "verbose", 0) - getattr(args, "quiet", 0)
    if loud:
        os.environ["SWARM_LOG"] = _LEVELS[max(0, min(4, 2 - loud))]
    level = os.environ.get("SWARM_LOG", "WARNING").strip().upper()
    if level not in _LEVELS:
        raise InputError(
            f"SWARM_LOG {os.environ['SWARM_LOG']!r}: not a log level "
            f"(one of {', '.join(v.lower() for v in _LEVELS)})"
        )
    logging.basicConfig(format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger().setLevel(level)  # also where a handler was there already


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    from swarm.app.inputs import join_negative_values

    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))  # --bbox -78,...
    parser = _build_parser()
    args = parser.parse_args(_join_negative_pairs(sys.argv[1:] if argv is None else argv))
    if getattr(args, "verbose", 0) and getattr(args, "quiet", 0):  # one before the subcommand
        parser.error("argument -q/--quiet: not allowed with argument -v/--verbose")
    try:
        _logging(args)
        if args.command == "plan" and args.what == "coverage":
            from swarm.app import plan_coverage

            result = plan_coverage.run_plan(args)
        elif args.command == "ground" and args.what == "ensemble":
            from swarm.app import ensemble

            result = ensemble.run(args)
        elif args.command == "ground" and args.what == "export":
            from ground_station import export as ground_export

            result = ground_export.run(args)
        elif args.command == "ground" and args.what is None:
            from ground_station import process as ground_process

            result = ground_process.run(args)
        elif args.command == "sim":
            from swarm.app import sim as sim_module

            result = sim_module.run(args)
        elif args.command == "world":
            from swarm.app import world as world_process

            result = world_process.run(args)
        elif args.command == "agent":
            from agents import process as agent_process

            result = agent_process.run(args)
        elif args.command == "keys" and args.what == "init":
            from swarm.security import pki

            result = pki.run(args)
        elif args.command == "experiment" and args.what == "coverage":
            from swarm.app import coverage_experiment

            result = coverage_experiment.run_cli(args)
        elif args.command == "experiment" and args.what == "sensing":
            from swarm.app import sensing_experiment

            result = sensing_experiment.run_cli(args)
        else:  # pragma: no cover - argparse requires a known subcommand
            parser.error("unknown command")
            return 2
    except SwarmError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return exit_code(exc)  # 2: usage (an InputError), 1: the work failed
    except OSError as exc:
        # a file-system problem while working (paths named on the command line are
        # checked before any work, as InputErrors): a runtime error
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"swarm: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
    if args.command == "agent" and getattr(args, "check", False) and not result["ok"]:
        # swarm agent --check found something wrong (printed above): the settings (2), or
        # what they point at (1)
        settings_ok = all(c["ok"] for c in result["checks"] if c["check"] == "settings")
        return 1 if settings_ok else 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
