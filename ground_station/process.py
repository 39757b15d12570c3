"""``swarm ground``: the ground-station process.

Opens the bus (an in-process Zenoh router), the mission store (SQLite) and
the PCE database (built from the scenario when the data folder has none),
then runs :class:`~ground_station.service.GroundStation` until SIGINT or
SIGTERM. On exit it prints a summary (one JSON object with ``--json``) and writes it to
``DATA/summary.json``; SIGUSR1 writes the summary so far there (every stored measurement
in the estimate first), which ``swarm sim`` reads for its report before a ``--linger``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import threading
import time
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from swarm.durable import write_json_atomic
from swarm.errors import InputError
from swarm.lifecycle import stop_on_signals

__all__ = ["add_arguments", "ensure_database", "run"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm ground``."""
    from swarm.bus.config import add_bus_arguments

    # the environment under the flag: read when the parser is built (by `swarm`, at run time)
    p.add_argument(
        "--mission", default=os.environ.get("FLOODSWARM_MISSION", "").strip() or "demo",
        help="mission id (env FLOODSWARM_MISSION)",
    )  # fmt: skip
    p.add_argument("--id", default="ground", help="node id of the ground station")
    add_bus_arguments(p)
    p.add_argument("--data-dir", default="ground-data", help="store and database folder")
    p.add_argument("--scenario", default="canyon", help="scenario the database is built from")
    p.add_argument("--database", default=None, help="PCE database file (default: build one)")
    p.add_argument(
        "--agent-database", default=None, metavar="FILE",
        help="the database served to the agents instead of --database: its reduced form "
        "(swarm ground ensemble --reduced), of the same model",
    )  # fmt: skip
    p.add_argument(
        "--reduced", action="store_true",
        help="with the database built here: also build its reduced form and serve that to "
        "the agents (drifter water only, quantised; docs/scale.md)",
    )  # fmt: skip
    p.add_argument("--members", type=int, default=40)
    p.add_argument("--order", type=int, default=2)
    p.add_argument("--estimate-period", type=float, default=1.0, help="s between estimates")
    p.add_argument(
        "--estimator", choices=("posterior", "pce", "model"), default="posterior",
        help="posterior: on the flood model, re-fitted around each posterior, with its "
        "calibrated model error (default); pce: MAP on the PCE; model: that refined on the "
        "flood model by finite differences",
    )  # fmt: skip
    p.add_argument(
        "--calibration-seeds", type=int, default=10,
        help="worlds the flood model's error is measured on at start (posterior)",
    )  # fmt: skip
    p.add_argument(
        "--scheduler", default=os.environ.get("FLOODSWARM_SCHEDULER", "").strip() or None,
        metavar="tcp://HOST:PORT",
        help="run the database's ensemble and the posterior's re-fits on the workers of this "
        "Dask scheduler (pip install 'floodswarm[cluster]'; env FLOODSWARM_SCHEDULER); "
        "default: local threads",
    )  # fmt: skip
    p.add_argument(
        "--scheduler-timeout", type=float, default=10.0, metavar="S",
        help="seconds to wait for the scheduler to answer (and 6x that for a first worker)",
    )  # fmt: skip
    p.add_argument("--duration", type=float, default=0.0, help="exit after this many s (0: run)")
    p.add_argument(
        "--dashboard", default="127.0.0.1:8080", metavar="HOST:PORT",
        help="where the web dashboard listens (port 0: any free one; 'off': none)",
    )  # fmt: skip
    p.add_argument(
        "--operator-token-file", default=None, metavar="FILE",
        help="file holding the operator token that enables the dashboard's controls (or set "
        "FLOODSWARM_OPERATOR_TOKEN); without one the dashboard is read-only",
    )  # fmt: skip
    p.add_argument("--push-hz", type=float, default=4.0, help="dashboard updates per second")
    p.add_argument(
        "--basemap", default=None, metavar="FILE",
        help="offline basemap under the dashboard's map: a PMTiles or MBTiles file of raster "
        "tiles (docs/dashboard.md says how to make one); without one a plain background",
    )  # fmt: skip
    p.add_argument(
        "--sim-truth", default=None, metavar="XI,...",
        help="simulation only: the hidden parameters (prior SDs), drawn on the dashboard, "
        "never used by the estimator",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON summary on exit")


def ensure_database(
    data_dir: Path, scenario: str, *, members: int, order: int, progress: bool,
    executor: Executor | None = None, reduced: bool = False,
) -> Path:  # fmt: skip
    """The data folder's database, built from ``scenario`` if it is not there yet (with
    ``reduced``, its reduced form too: :func:`reduced_path`)."""
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database

    path = data_dir / f"pce-{scenario}-o{order}-m{members}.h5"
    if not path.exists() or (reduced and not reduced_path(path).exists()):
        build_database(
            load_scenario(scenario), path, members=members, holdout=10, order=order,
            progress=progress, executor=executor, reduced=reduced_path(path) if reduced else None,
        )  # fmt: skip
    return path


def reduced_path(db_path: Path) -> Path:
    """Where the reduced form of the database ``db_path`` is kept."""
    return db_path.with_name(db_path.stem + "-reduced.h5")


def operator_token(path: str | None) -> str | None:
    """The operator token: from ``path``, else ``$FLOODSWARM_OPERATOR_TOKEN``, else None."""
    if path:
        try:
            token = Path(path).read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise InputError(f"--operator-token-file {path}: {exc.strerror or exc}") from None
        if not token:
            raise InputError(f"--operator-token-file {path}: the file is empty")
        return token
    return os.environ.get("FLOODSWARM_OPERATOR_TOKEN") or None


def dashboard_config(args: argparse.Namespace, data: Path) -> Any:
    """The :class:`DashboardConfig` of the flags, None for ``--dashboard off``."""
    from ground_station.dashboard import DashboardConfig, parse_listen
    from ground_station.dashboard import audit_path as audit

    if str(args.dashboard).lower() in ("off", "none", ""):
        return None
    host, port = parse_listen(args.dashboard)
    cfg = DashboardConfig(host=host, port=port, push_hz=args.push_hz,
                          token=operator_token(args.operator_token_file), audit_path=audit(data),
                          basemap=None if args.basemap is None else Path(args.basemap))  # fmt: skip
    cfg.check()  # a missing or unreadable basemap stops the ground here, before the bus opens
    return cfg


def parse_truth(text: str | None) -> list[float] | None:
    """``--sim-truth`` as floats."""
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--sim-truth {text!r}: expected numbers separated by commas") from None


def _summary(
    args: argparse.Namespace, ground: Any, store: Any, node: Any, dash: Any, db_path: Path,
    t0: float,
) -> dict[str, Any]:  # fmt: skip
    """What the ground knows of the mission: its store's counts and ids, the estimate, the bus."""
    counts = store.counts(args.mission)
    return {
        "node": args.id,
        "mission": args.mission,
        "database": str(db_path),
        # what the agents were served: this database or its reduced form
        "agent_database": {
            "path": str(ground.agent_db_path),
            "sha256": ground.db_sha,
            "bytes": ground.agent_db_path.stat().st_size,
        },
        "estimate_version": ground.version,
        "measurements": counts.measurements,
        "drops": counts.drops,
        "estimates": counts.estimates,
        "duplicates": counts.duplicates,
        # how the estimates went out: one sample, or packed in chunks (the last one's sizes)
        "estimates_sent": {
            "sample": sum(e["as"] == "sample" for e in ground.sent),
            "chunks": sum(e["as"] == "chunks" for e in ground.sent),
            "last": ground.sent[-1] if ground.sent else None,
        },
        "rejected": ground.rejected,
        "bus": node.counters.snapshot(),
        "bad_messages": node.stats.snapshot(),
        "xi": ground.estimate.xi.tolist() if ground.estimate is not None else None,
        "cov": ground.estimate.cov.tolist() if ground.estimate is not None else None,
        "lower": ground.estimate.lower.tolist() if ground.estimate is not None else None,
        "upper": ground.estimate.upper.tolist() if ground.estimate is not None else None,
        "history": ground.history,
        "drop_cells": [
            {"agent": d.message.agent, "step": d.message.step, "cell": list(d.message.cell)}
            for d in store.drops(args.mission)
        ],
        "measurement_ids": sorted(
            m.message.measurement_id for m in store.measurements(args.mission)
        ),
        "seconds": time.time() - t0,
        "written_at": time.time(),
        "dashboard": None
        if dash is None
        else {
            "url": dash.url,
            "commands_accepted": dash.commands_accepted,
            "commands_refused": dash.commands_refused,
        },
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the ground station until a signal (or ``--duration``); return the summary.

    Settings: the flags, else the environment (``FLOODSWARM_MISSION``, the bus's
    :data:`swarm.bus.config.ENV`), else the defaults; the bus's merge key by key
    over the ``--bus-config`` file.
    """
    from swarm.bus.config import BusConfig
    from swarm.pce.cluster import ensemble_executor

    cfg = BusConfig.from_args(args.listen, args.connect, args.bus_config)
    with contextlib.ExitStack() as stack:
        executor = (
            stack.enter_context(
                ensemble_executor(
                    args.scheduler,
                    timeout_s=args.scheduler_timeout,
                    workers_timeout_s=6 * args.scheduler_timeout,
                )
            )
            if args.scheduler
            else None
        )
        return _serve(args, cfg, executor)


def _serve(args: argparse.Namespace, cfg: Any, executor: Executor | None) -> dict[str, Any]:
    """:func:`run` with its bus settings and its executor (None: local threads)."""
    from ground_station.service import GroundConfig, GroundStation
    from ground_station.store import SQLiteStore
    from swarm.bus.node import BusNode

    data = Path(args.data_dir)
    data.mkdir(parents=True, exist_ok=True)
    dash_cfg = dashboard_config(args, data)  # bad dashboard settings fail before the build
    db_path = (
        Path(args.database)
        if args.database
        else ensure_database(
            data,
            args.scenario,
            members=args.members,
            order=args.order,
            progress=not args.json,
            executor=executor,
            reduced=args.reduced,
        )
    )
    if not db_path.exists():
        raise InputError(f"--database {db_path}: no such file")
    if args.reduced and args.database:
        raise InputError(
            "--reduced builds with the database; with --database give --agent-database"
        )
    agent_db = (
        Path(args.agent_database)
        if args.agent_database
        else reduced_path(db_path)
        if args.reduced
        else None
    )
    if agent_db is not None and not agent_db.exists():
        raise InputError(f"--agent-database {agent_db}: no such file")
    truth = parse_truth(args.sim_truth)
    stop = stop_on_signals("ground")
    snapshot = threading.Event()
    signal.signal(signal.SIGUSR1, lambda _s, _f: snapshot.set())
    t0 = time.time()
    store = SQLiteStore(data / "ground.sqlite", args.mission)
    try:
        with BusNode(
            cfg, mission=args.mission, node_id=args.id, role="ground", announce=False
        ) as node:
            from swarm.flood.scenario import load_scenario

            ground = GroundStation(
                node,
                store,
                db_path,
                GroundConfig(
                    estimate_period_s=args.estimate_period,
                    estimator=args.estimator,
                    calibration_seeds=args.calibration_seeds,
                ),
                scenario=load_scenario(args.scenario),
                executor=executor,
                agent_database=agent_db,
            )
            ground.start()
            dash = None
            if dash_cfg is not None:
                from ground_station.dashboard import start_dashboard

                dash = start_dashboard(
                    node, ground, dash_cfg, bed=ground.scenario.terrain.z, truth=truth, store=store
                )
                print(f"ground {args.id}: dashboard {dash.url}"
                      f" (controls {'on' if dash.controls else 'off: read-only'})", flush=True)  # fmt: skip
            node.announce()  # subscriptions and queryables first, then the liveliness token
            print(
                f"ground {args.id}: ready on {', '.join(cfg.listen) or '(no listen)'}", flush=True
            )
            while not stop.wait(0.05):
                ground.tick()
                if snapshot.is_set():  # SIGUSR1: the summary so far, e.g. for swarm sim's report
                    snapshot.clear()
                    ground.tick(flush=True)  # every stored measurement in the estimate
                    now = _summary(args, ground, store, node, dash, db_path, t0)
                    write_json_atomic(data / "summary.json", {**now, "final": False})
                if args.duration and time.time() - t0 >= args.duration:
                    break
            ground.tick(flush=True)
            if dash is not None:
                dash.close()
            ground.close()
            summary = _summary(args, ground, store, node, dash, db_path, t0)
            summary["final"] = True
            write_json_atomic(data / "summary.json", summary)
    finally:
        store.close()
    if not args.json:
        print(
            f"ground {args.id}: {summary['measurements']} measurements, {summary['drops']} drops,"
            f" estimate v{summary['estimate_version']}, {summary['duplicates']} duplicates",
            flush=True,
        )
    return summary
