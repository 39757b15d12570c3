"""``swarm agent``: one UAV's process.

Opens the bus (an in-process Zenoh router) and runs
:class:`~agents.agent.Agent` until the mission is flown and every event is
acknowledged, or SIGINT / SIGTERM.

Settings merge key by key: the defaults, the TOML file (``--config``,
:mod:`agents.config`), the environment (:data:`agents.config.AGENT_ENV`), then
the flags. The bus settings likewise: the file's ``[bus]`` table, the
``--bus-config`` file (``swarm keys init``'s, with ``tls`` and ``signing``),
the environment (:data:`swarm.bus.config.ENV`), then ``--listen`` /
``--connect`` (:meth:`~swarm.bus.config.BusConfig.from_args`). Mission time
comes from ``epoch`` / ``time_scale`` / ``first_step`` / ``steps``, or, without
an epoch, from the mission clock on the bus (``swarm/<m>/clock``, served by ``swarm world`` in simulation).
Drifters are read from the simulated world
(:class:`~agents.sensors.WorldSensor`); the vehicle is the simulated point
mass or an autopilot over MAVLink (``--mavlink URL``).

``--check`` runs nothing: it checks the settings, the data folder, the
bus (the ground reached within ``--check-timeout``), the mission clock and
the autopilot link, prints one line per check and exits 1 if any failed.
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm.errors import InputError, SwarmError
from swarm.lifecycle import stop_on_signals

if TYPE_CHECKING:
    from agents.config import AgentFile
    from swarm.bus.config import BusConfig

__all__ = ["add_arguments", "bus_config", "check", "run", "settings"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm agent`` (each overrides the same setting of ``--config``)."""
    from swarm.bus.config import add_bus_arguments

    p.add_argument("--config", default=None, help="settings file (TOML, see docs/agent.toml)")
    p.add_argument("--id", default=None, help="agent id, e.g. uav1")
    p.add_argument("--mission", default=None, help="mission id (default: demo)")
    add_bus_arguments(p, listen_example="tcp/0.0.0.0:7448")
    p.add_argument(
        "--data-dir", default=None,
        help="outbox and database folder, {id} filled in (default: agent-ID)",
    )  # fmt: skip
    _identity_arguments(p)
    p.add_argument("--start-cell", default=None, help="row,col on the database grid")
    p.add_argument(
        "--start",
        default=None,
        metavar="LON,LAT",
        help="where the UAV starts, WGS84 degrees, e.g. --start=-118.3,34.33 (instead of --start-cell)",
    )
    p.add_argument(
        "--epoch", type=float, default=None, help="unix time of step 0 (default: the bus clock)"
    )
    p.add_argument("--time-scale", type=float, default=None, help="mission s per wall s")
    p.add_argument("--first-step", type=int, default=None, help="database step of planning step 0")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--horizon", type=int, default=None)
    p.add_argument(
        "--certify", choices=("auto", "cvxpy", "fw", "off"), default=None,
        help="how plans not proven optimal are certified (planning.certify; default auto: "
        "cvxpy's SDP up to x5 real time, Frank-Wolfe faster)",
    )  # fmt: skip
    p.add_argument(
        "--clock-timeout", type=float, default=None, help="s to wait for the mission clock"
    )
    p.add_argument("--vehicle", choices=("sim", "mavlink"), default=None, help="vehicle backend")
    p.add_argument(
        "--takeoff", action="store_true", default=None,
        help="arm and take off to the planning altitude once the autopilot answers "
        "(vehicle.takeoff; without it the operator launches the UAV)",
    )  # fmt: skip
    p.add_argument(
        "--mavlink", default=None, metavar="URL",
        help="autopilot link, e.g. udp:127.0.0.1:14550 (implies --vehicle mavlink)",
    )  # fmt: skip
    p.add_argument("--log-file", default=None, help="log to this file (default: stderr)")
    p.add_argument(
        "--check", action="store_true",
        help="check the settings, the bus reach and the autopilot link, print what is wrong",
    )  # fmt: skip
    p.add_argument(
        "--check-timeout", type=float, default=5.0, help="s to wait for the ground in --check"
    )
    p.add_argument(
        "--timeout", type=float, default=0.0, help="give up after this many s (0: never)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary on exit")


def _identity_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of an agent that takes its identity at start (:mod:`agents.identity`)."""
    p.add_argument(
        "--claim", default=None, metavar="KEYS",
        help="claim a free identity of this key folder (swarm keys init --slots N): the id "
        "(or --id's), its KEYS/<id>/bus.json5 unless --bus-config is given (docs/compose.md)",
    )  # fmt: skip
    p.add_argument("--claims-dir", default=None,
                   help="writable folder of the claims (default KEYS/claims)")  # fmt: skip
    p.add_argument("--holder", default=None,
                   help="who claims, the same across restarts (default: the host name)")  # fmt: skip
    p.add_argument(
        "--start-cells", default=None, metavar="'R,C R,C ...'",
        help="with --claim: the start cell of each slot, in order (repeated when shorter)",
    )  # fmt: skip
    p.add_argument(
        "--mesh-listen", default=None, metavar="PROTO/NAME:PORT",
        help="also listen on this host's own address among NAME's (a DNS name of every "
        "UAV's mesh address), e.g. tls/uav-mesh:7448",
    )  # fmt: skip
    p.add_argument(
        "--autoconnect", action="store_true", default=None,
        help="link to every router the bus gossips about (bus autoconnect; docs/bus.md)",
    )  # fmt: skip


def settings(args: argparse.Namespace, environ: Mapping[str, str] | None = None) -> AgentFile:
    """The settings: defaults, then ``--config``, then the environment, then the flags; checked.

    Parameters
    ----------
    environ : mapping, optional
        The environment (:data:`agents.config.AGENT_ENV`); default ``os.environ``.

    Raises
    ------
    AgentConfigError
        A bad file, variable or setting (named with where it came from), or a required
        one (id, start cell) missing.
    """
    from agents.config import (
        AgentConfigError,
        environment_settings,
        load_agent_file,
        parse_agent_settings,
    )

    env = os.environ if environ is None else environ
    base = load_agent_file(args.config) if args.config else parse_agent_settings({})
    data = base.model_dump()
    origins: dict[str, str] = {}

    def put(key: str, value: Any, origin: str) -> None:
        *sections, name = key.split(".")
        target = data
        for sec in sections:
            target = target[sec]
        target[name] = value
        origins[key] = origin
        if key in ("start", "start_cell"):  # one start: the later layer's replaces the other
            data["start_cell" if key == "start" else "start"] = None

    for name, key, value in environment_settings(env):
        put(key, value, f"${name}")
        if key == "vehicle.url":
            put("vehicle.kind", "mavlink", f"${name}")
    flags: list[tuple[str, Any, str]] = [
        ("id", args.id, "--id"), ("mission", args.mission, "--mission"),
        ("data_dir", args.data_dir, "--data-dir"),
        ("start_cell", None if args.start_cell is None else _cell(args.start_cell), "--start-cell"),
        ("start", None if args.start is None else
         "autopilot" if args.start == "autopilot" else _lonlat(args.start), "--start"),
        ("timing.epoch", args.epoch, "--epoch"),
        ("timing.time_scale", args.time_scale, "--time-scale"),
        ("timing.first_step", args.first_step, "--first-step"),
        ("timing.steps", args.steps, "--steps"),
        ("timing.clock_timeout_s", args.clock_timeout, "--clock-timeout"),
        ("planning.horizon", args.horizon, "--horizon"),
        ("planning.certify", args.certify, "--certify"),
        ("vehicle.url", args.mavlink, "--mavlink"),
        ("vehicle.kind", "mavlink" if args.mavlink is not None else None, "--mavlink"),
        ("vehicle.kind", args.vehicle, "--vehicle"), ("log.file", args.log_file, "--log-file"),
        ("vehicle.takeoff", args.takeoff, "--takeoff"),
    ]  # fmt: skip
    for key, value, flag in flags:
        if value is not None:
            put(key, value, flag)
    where = f"agent config {args.config!r}" if args.config else "agent settings"
    cfg = parse_agent_settings(data, source=where, origins=origins)
    if cfg.id is None:
        raise AgentConfigError(
            f"{where}: id: required (set it in the file, $FLOODSWARM_AGENT_ID, --id or --claim)"
        )
    if "{id}" in cfg.data_dir:
        cfg = cfg.model_copy(update={"data_dir": cfg.data_dir.replace("{id}", cfg.id)})
    if (cfg.start_cell is None) == (cfg.start is None):
        raise AgentConfigError(
            f'{where}: start: give one of start = [lon, lat] (or "autopilot") and '
            "start_cell = [row, col] (in the file, $FLOODSWARM_START_CELL, or --start / "
            "--start-cell)"
        )
    if cfg.vehicle.kind == "mavlink" and not cfg.vehicle.url:
        raise AgentConfigError(f"{where}: vehicle.url: required for the mavlink vehicle")
    return cfg


def bus_config(
    args: argparse.Namespace, cfg: AgentFile, environ: Mapping[str, str] | None = None
) -> BusConfig:
    """The bus settings, key by key: the file's ``[bus]`` table, the ``--bus-config`` file
    (or ``$FLOODSWARM_BUS_CONFIG``), the environment, then ``--listen`` (and
    ``--mesh-listen``'s address), ``--connect`` and ``--autoconnect``."""
    import dataclasses

    from agents.identity import mesh_endpoint
    from swarm.bus.config import BusConfig

    listen = args.listen
    if getattr(args, "mesh_listen", None):
        listen = [*(args.listen or []), mesh_endpoint(args.mesh_listen)]
        log.info("agent %s: listening on the mesh at %s", cfg.id, listen[-1])
    where = f"[bus] of agent config {args.config!r}" if args.config else "[bus]"
    bus = BusConfig.from_args(
        listen, args.connect, args.bus_config, base=cfg.bus, base_source=where, environ=environ,
    )  # fmt: skip
    if getattr(args, "autoconnect", None):
        bus = dataclasses.replace(bus, autoconnect=True)
    return bus


def make_vehicle_factory(cfg: AgentFile) -> Callable[[Any], Any] | None:
    """``factory(database) -> Vehicle`` for the mavlink backend (None: the simulated one).

    The vehicle works in the database grid's own frame (:attr:`GridInfo.frame`), so
    that the cell the planner chose is the cell the autopilot flies to and reports.
    ``factory(None)`` (no map yet, ``--check``) uses a frame around the file's
    ``origin_lat``/``origin_lon`` (or 0, 0): only the link is checked then.
    """
    if cfg.vehicle.kind != "mavlink":
        return None
    v = cfg.vehicle
    key = v.signing_key()

    def factory(db: Any) -> Any:
        from agents.vehicles.mavlink import DropConfig, MavlinkVehicle
        from swarm.geo import MapFrame

        if db is not None:
            frame = db.grid.frame
        else:
            frame = MapFrame.around(v.origin_lat or 0.0, v.origin_lon or 0.0)
        return MavlinkVehicle(
            v.url, frame=frame, home_alt_m=v.origin_alt_m,
            drop=DropConfig(**v.drop.model_dump()), signing_key=key,
            heartbeat_timeout_s=v.heartbeat_timeout_s, link_timeout_s=v.link_timeout_s,
            smooth=v.smooth_path, speed_m_s=v.speed_m_s, accel_m_s2=v.accel_m_s2,
            path_sample_s=v.path_sample_s,
        )  # fmt: skip

    return factory


def _cell(text: str) -> tuple[int, int]:
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError as exc:
        raise InputError(f"--start-cell {text!r}: expected row,col") from exc
    return r, c


def _lonlat(text: str) -> tuple[float, float]:
    try:
        lon, lat = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise InputError(f"--start {text!r}: expected LON,LAT in degrees") from exc
    if not (abs(lon) <= 180 and abs(lat) <= 90):
        raise InputError(f"--start {text!r}: not a WGS84 longitude, latitude")
    return lon, lat


def _query_clock(node: Any, mission: str, timeout: float = 2.0) -> Any:
    from swarm.bus.keys import clock_key
    from swarm.messages import MissionClock

    for _, msg in node.query(clock_key(mission), timeout=timeout):
        if isinstance(msg, MissionClock):
            return msg
    return None


def _timing(node: Any, cfg: AgentFile, stop: threading.Event) -> tuple | None:
    """(epoch, time scale, first step, steps): from the settings, or from the mission clock."""
    t = cfg.timing
    if t.epoch is not None:
        return t.epoch, t.time_scale, t.first_step, t.steps
    end = time.monotonic() + t.clock_timeout_s
    while time.monotonic() < end and not stop.is_set():
        msg = _query_clock(node, cfg.mission)
        if msg is not None:
            log.info("agent %s: mission clock from %s: epoch %.3f, x%g, steps %d..%d",
                     cfg.id, msg.src, msg.epoch, msg.time_scale, msg.first_step,
                     msg.first_step + msg.steps - 1)  # fmt: skip
            return msg.epoch, msg.time_scale, msg.first_step, msg.steps
        stop.wait(0.5)
    return None


def _log_to(cfg: AgentFile) -> None:
    """Send the log to the settings' file, at their level (SWARM_LOG, and so -v/-q, win)."""
    root = logging.getLogger()
    if "SWARM_LOG" not in os.environ:
        root.setLevel(cfg.log.level.upper())
    if cfg.log.file:
        try:
            h = logging.FileHandler(cfg.log.file, encoding="utf-8")
        except OSError as exc:
            raise InputError(f"log.file {cfg.log.file!r}: cannot open: {exc.strerror}") from None
        h.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        root.addHandler(h)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Fly the mission (or, with ``--check``, check it can be flown); return the summary."""
    from agents.agent import Agent, AgentConfig
    from agents.identity import apply_claim
    from agents.sensors import WorldSensor
    from swarm.bus.node import BusNode

    apply_claim(args)  # --claim: the id, its keys, its start (a one-line error if none)
    if args.check:
        return check(args)
    cfg_file = settings(args)
    bus_cfg = bus_config(args, cfg_file)
    _log_to(cfg_file)
    assert cfg_file.id is not None
    aid: str = cfg_file.id
    stop = stop_on_signals(f"agent {aid}")
    t0 = time.time()
    from swarm.sensing.warmup import warm_up

    log.info("agent %s: planners ready in %.2f s", aid, warm_up())
    with BusNode(
        bus_cfg, mission=cfg_file.mission, node_id=aid, role="agent", announce=False
    ) as node:
        timing = _timing(node, cfg_file, stop)
        if timing is None:
            raise SwarmError(  # the settings were fine: a runtime error (exit 1)
                f"no mission clock on the bus within {cfg_file.timing.clock_timeout_s:g} s "
                "(start `swarm world`, or give --epoch)"
            )
        epoch, scale, first, steps = timing
        planning = cfg_file.planning.model_dump()
        planning["depth_error_m"] = planning["depth_error_m"] or None  # 0: no depth sensor
        cfg = AgentConfig(
            agent_id=aid, start_cell=cfg_file.start_cell,
            start_lonlat=None if cfg_file.start == "autopilot" else cfg_file.start,
            start_from_vehicle=cfg_file.start == "autopilot", takeoff=cfg_file.vehicle.takeoff,
            data_dir=Path(cfg_file.data_dir or f"agent-{aid}"), epoch=epoch, time_scale=scale,
            first_step=first, steps=steps, **planning,
        )  # fmt: skip
        agent = Agent(
            node, cfg, WorldSensor(node), vehicle_factory=make_vehicle_factory(cfg_file),
            started_at=t0,
        )  # fmt: skip
        try:
            agent.start()
            node.announce()
            print(f"agent {aid}: ready", flush=True)
            while not stop.wait(0.02):
                agent.tick()
                if agent.finished():
                    break
                if args.timeout and time.time() - t0 > args.timeout:
                    log.warning(
                        "agent %s: timeout with %d events queued", aid, agent.outbox.depth()
                    )
                    break
            # the report file (<data_dir>/report.json) has all of it; stdout keeps its dict
            summary = agent.report(seconds=time.time() - t0).summary()
        finally:
            agent.close()
    if not args.json:
        print(
            f"agent {aid}: {summary['steps_flown']} steps, {summary['queued']} queued,"
            f" estimate v{summary['estimate_version']}",
            flush=True,
        )
    return summary


def check(args: argparse.Namespace) -> dict[str, Any]:
    """``swarm agent --check``: one line per check on stdout; ``ok`` False when any failed."""
    checks: list[dict[str, Any]] = []

    def say(name: str, ok: bool | str | None, detail: str) -> None:
        """``ok`` None: not checked (it depends on a check that failed); "warn": works, but
        should not be flown like that."""
        checks.append({"check": name, "ok": ok, "detail": detail})
        if not args.json:
            word = {True: "ok  ", False: "FAIL", None: "skip", "warn": "WARN"}[ok]
            print(f"{word}  {name:<10} {detail}", flush=True)

    def result() -> dict[str, Any]:
        return {"ok": all(c["ok"] is not False for c in checks), "checks": checks}

    try:
        cfg = settings(args)
        bus = bus_config(args, cfg)
    except SwarmError as exc:
        say("settings", False, str(exc))
        return result()
    say("settings", True, f"{args.config or 'flags only'}: agent {cfg.id}, mission {cfg.mission}")
    data_dir = Path(cfg.data_dir or f"agent-{cfg.id}")
    try:
        data_dir.mkdir(parents=True, exist_ok=True)
        probe = data_dir / ".write-check"
        probe.write_bytes(b"")
        probe.unlink()
        say("data_dir", True, f"{data_dir} is writable")
    except OSError as exc:
        say("data_dir", False, f"{data_dir}: {exc.strerror or exc}")
    _check_bus(cfg, bus, args.check_timeout, say)
    _check_vehicle(cfg, say)
    return result()


def _check_bus(cfg: AgentFile, bus: BusConfig, timeout: float, say: Callable[..., None]) -> None:
    from swarm.bus.node import BusNode

    ground = cfg.planning.ground_id
    # with signed payloads the check speaks as the agent itself (its key is in the roster)
    node_id = str(cfg.id) if bus.signing is not None else f"{cfg.id}-check"
    try:
        node = BusNode(bus, mission=cfg.mission, node_id=node_id, role="agent", announce=False)
    except SwarmError as exc:
        say("bus", False, str(exc))
        return
    if bus.secure:
        say("security", True, f"mutual TLS links, payloads signed as {cfg.id}")
    else:
        say("security", "warn", "insecure: plain links or unsigned payloads (swarm keys init; "
                                "docs/security.md)")  # fmt: skip
    with node:
        end = time.monotonic() + timeout
        state = node.link_state(ground)
        while state == "lost" and time.monotonic() < end:
            time.sleep(0.1)
            state = node.link_state(ground)
        where = ", ".join(bus.connect) or "no connect endpoints"
        if state == "lost":
            say("bus", False, f"ground {ground!r} not reached within {timeout:g} s ({where})")
        else:
            say("bus", True, f"ground {ground!r} reached ({state}) via {where}")
        if cfg.timing.epoch is not None:
            say("clock", True, f"epoch {cfg.timing.epoch:.3f} from the settings")
        else:
            msg = _query_clock(node, cfg.mission) if state != "lost" else None
            if state == "lost":
                say("clock", None, "not checked: the bus reaches no ground")
            elif msg is None:
                say("clock", False, "no mission clock on the bus and no timing.epoch set")
            else:
                say("clock", True, f"mission clock from {msg.src}: x{msg.time_scale:g}, "
                                   f"{msg.steps} steps")  # fmt: skip


def _check_vehicle(cfg: AgentFile, say: Callable[..., None]) -> None:
    if cfg.vehicle.kind == "sim":
        say("autopilot", True, "simulated vehicle: nothing to reach")
        return
    v = cfg.vehicle
    try:
        factory = make_vehicle_factory(cfg)  # reads the signing key: its errors are a FAIL too
        assert factory is not None
        veh = factory(None)
        try:
            info = veh.start()
        finally:
            veh.close()
    except SwarmError as exc:
        say("autopilot", False, str(exc))
        return
    say("autopilot", True, f"{v.url}: {info.autopilot} ({info.kind}), heartbeat received")
