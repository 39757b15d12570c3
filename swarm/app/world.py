"""``swarm world``: the simulated world as its own process on the bus (simulation only).

It owns the hidden truth (:class:`~swarm.world.model.World`) and the
mission's simulated time, and serves both:

- ``swarm/<m>/clock``: a queryable answering :class:`~swarm.messages.MissionClock`
  (epoch, time scale, planning step), so every process shares one time;
- ``swarm/<m>/world/drifter/<id>/<ms>``: a queryable answering
  :class:`~swarm.messages.DrifterFix`, the drifter's GPS track over the read
  window ending at ``<ms>`` mission milliseconds; the query carries the
  drifter's :class:`~swarm.messages.DropEvent`, which puts the drifter in the
  water if the world has not heard the drop on ``agent/*/drop`` yet.

The world also keeps the mission honest about its speed: when an agent's
state shows it two planning steps or more behind the clock, or a new late
drop (the machine cannot keep up with ``--time-scale``), the world halves the time scale, keeping
mission time continuous, publishes the new :class:`~swarm.messages.MissionClock`
on ``swarm/<m>/clock`` and says so in its log and summary (``clock_changes``);
the agents and ``swarm sim`` adopt it. An agent the operator holds or recalls is not
behind the clock (nor for two steps after it resumes). ``--no-keep-up`` turns this off.

The truth is never published. On exit (SIGINT, SIGTERM or ``--duration``) it
writes ``world.json`` (the hidden parameters, what it served) and
``drifters.geojson`` (every drifter's track) in ``--out``; with ``--json`` the
summary also goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from swarm.errors import InputError
from swarm.lifecycle import stop_on_signals

__all__ = ["add_arguments", "run"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm world``."""
    from swarm.bus.config import add_bus_arguments

    p.add_argument("--mission", default="demo", help="mission id")
    p.add_argument("--id", default="world", help="node id")
    add_bus_arguments(p, listen_example="tcp/127.0.0.1:7450")
    p.add_argument("--scenario", default="canyon")
    p.add_argument("--truth-seed", "--seed", type=int, default=0, help="seed of the truth")
    p.add_argument("--first-step", type=int, default=0, help="database step of planning step 0")
    p.add_argument("--steps", type=int, default=20, help="planning steps of the mission")
    p.add_argument(
        "--time-scale", "--speedup", type=float, default=1.0, help="mission s per wall s"
    )
    p.add_argument("--epoch", type=float, default=None, help="unix time of mission time 0")
    p.add_argument("--start-in", type=float, default=10.0, help="s to mission time 0 (no --epoch)")
    p.add_argument("--gps-error", type=float, default=0.25, help="drifter GPS error bound, m")
    p.add_argument("--read-window", type=float, default=10.0, help="drifter read window, s")
    p.add_argument(
        "--truth", choices=("model-error", "same-model"), default="model-error",
        help="model-error: the hidden flood is not the ground's model (finer grid, correlated "
        "rain; docs/world.md); same-model: the model itself",
    )  # fmt: skip
    p.add_argument("--draft", type=float, default=0.05, help="depth a drifter needs to float, m")
    p.add_argument("--depth-error", type=float, default=0.02, help="drifter depth sensor SD, m")
    p.add_argument(
        "--no-depth", dest="depth_sensor", action="store_false",
        help="drifters carry no depth sensor (velocity only, the PCE paper)",
    )  # fmt: skip
    p.add_argument(
        "--no-keep-up", dest="keep_up", action="store_false",
        help="never slow the mission down when agents fall behind the clock",
    )  # fmt: skip
    p.add_argument("--out", default="world-data", help="folder for world.json and tracks")
    p.add_argument("--duration", type=float, default=0.0, help="exit after this many s (0: run)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on exit")


def _geojson(world: Any) -> dict[str, Any]:
    """Every drifter's track, WGS84 lon/lat (GeoJSON), with the local metres as properties."""
    from swarm.pce.build import scenario_grid

    grid = scenario_grid(world.scenario)
    feats = []
    for d in world.drifters.values():
        lon, lat = grid.to_lonlat([p[1] for p in d.track], [p[2] for p in d.track])
        feats.append(
            {
                "type": "Feature",
                "properties": {
                    "drifter": d.drifter_id,
                    "agent": d.agent,
                    "dropped_at_s": d.dropped_at_s,
                    "times_s": [round(p[0], 3) for p in d.track],
                    "local_xy_m": [[round(p[1], 2), round(p[2], 2)] for p in d.track],
                },
                "geometry": {
                    "type": "LineString",
                    "coordinates": [
                        [round(float(x), 7), round(float(y), 7)]
                        for x, y in zip(lon, lat, strict=True)
                    ],
                },
            }
        )
    return {"type": "FeatureCollection", "name": "drifters (WGS84 lon/lat)", "features": feats}


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Serve the world until a signal (or ``--duration``); return the summary."""
    from swarm.bus.config import BusConfig
    from swarm.bus.keys import agents_selector, clock_key, drifters_selector, parse_key
    from swarm.bus.node import BusNode, SequenceCounter
    from swarm.messages import AgentState, DrifterFix, DropEvent, Message, MissionClock
    from swarm.world.clock import MissionTimeline
    from swarm.world.model import WorldError, hidden_parameters

    _check_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = _load_scenario(args)
    xi = hidden_parameters(args.truth_seed, len(sc.priors))
    t0 = time.time()
    world = _make_world(args, sc, xi)
    depth_sensor = bool(args.depth_sensor)
    epoch = args.epoch if args.epoch is not None else time.time() + args.start_in
    clock = MissionTimeline(epoch, float(args.time_scale), world.step_s, args.steps,
                            keep_up=args.keep_up)  # fmt: skip
    lock = threading.Lock()
    seq = SequenceCounter()
    served = {"clock": 0, "reads": 0, "refused": 0, "drops_heard": 0}
    node_ref: list[Any] = []

    def mission_s(unix: float) -> float:
        return clock.mission_s(unix)

    def clock_msg() -> MissionClock:
        return MissionClock(
            src=args.id, seq=seq(), time=time.time(), mission=args.mission, epoch=clock.epoch,
            time_scale=clock.time_scale, step_s=world.step_s, first_step=args.first_step,
            steps=args.steps,
        )  # fmt: skip

    def on_state(_key: str, msg: Message) -> None:
        """Halve the time scale when an agent is two steps or more behind the clock, or late."""
        if not isinstance(msg, AgentState):
            return
        with lock:
            change = clock.on_state(msg.agent, msg.plan_step, time.time(), mode=msg.mode,
                                    command=msg.command, late_drops=msg.late_drops)  # fmt: skip
            fresh = clock_msg() if change is not None else None
        if change is None or fresh is None:
            return
        log.warning(
            "world: %s %s at mission time %.0f s: this machine does not keep up; slowing the "
            "mission to x%g", change.agent, change.why(), change.at_mission_s, change.time_scale,
        )  # fmt: skip
        if node_ref:
            node_ref[0].publish_reliable(clock_key(args.mission), fresh)

    def put_drop(d: DropEvent) -> None:
        with lock:
            world.drop(d.drifter_id, d.agent, d.x_m, d.y_m, mission_s(d.dropped_at))

    def on_drop(_key: str, msg: Message) -> None:
        if isinstance(msg, DropEvent):
            try:
                put_drop(msg)
                served["drops_heard"] += 1
            except WorldError as exc:
                log.warning("world: %s", exc)

    def answer_clock(asked: str, _req: Message | None) -> Iterator[tuple[str, Message]]:
        served["clock"] += 1
        with lock:
            msg = clock_msg()
        yield clock_key(args.mission), msg

    def answer_read(asked: str, req: Message | None) -> Iterator[tuple[str, Message]]:
        key = parse_key(asked)  # a concrete key: one drifter, one time
        if not isinstance(req, DropEvent) or req.drifter_id != key.node:
            served["refused"] += 1
            raise WorldError(f"{asked}: the query must carry the drifter's DropEvent")
        t1 = (key.index or 0) / 1000.0
        if t1 > mission_s(time.time()) + 1.0:
            served["refused"] += 1
            raise WorldError(f"{asked}: the read window ends in the future")
        put_drop(req)
        with lock:
            r = world.read(req.drifter_id, t1, args.read_window)
        served["reads"] += 1
        yield asked, DrifterFix(
            src=args.id, seq=seq(), time=time.time(), mission=args.mission,
            drifter_id=r.drifter_id, t0_s=r.t0_s, t1_s=r.t1_s, x_m=r.x_m, y_m=r.y_m,
            velocity=r.velocity, error_bound=r.error_bound,
            depth_m=r.depth_m if depth_sensor else None,
            depth_error_m=r.depth_error_m if depth_sensor else None, stranded=r.stranded,
        )  # fmt: skip

    stop = stop_on_signals("world")
    cfg = BusConfig.from_args(args.listen, args.connect, args.bus_config)
    with BusNode(cfg, mission=args.mission, node_id=args.id, role="world", announce=False) as node:
        node_ref.append(node)
        node.subscribe(agents_selector(args.mission, "drop"), on_drop)
        node.subscribe(agents_selector(args.mission, "state"), on_state, reliable=False)
        node.declare_queryable(clock_key(args.mission), answer_clock)
        node.declare_queryable(drifters_selector(args.mission), answer_read)
        node.announce()
        print(
            f"world {args.id}: ready, mission time 0 at {clock.epoch:.3f}, x{clock.time_scale:g}",
            flush=True,
        )
        while not stop.wait(0.1):
            if args.duration and time.time() - t0 >= args.duration:
                break
        bus = node.counters.snapshot()
    return _finish(args, out, sc, xi, world, clock, served, bus, t0)


def _make_world(args: argparse.Namespace, sc: Any, xi: Any) -> Any:
    """The hidden truth of ``--truth``, with the drifters' draft and depth sensor."""
    from swarm.world.model import World
    from swarm.world.truth import TruthSpec

    return World(
        sc, xi, truth=TruthSpec(kind=args.truth), first_step=args.first_step,
        gps_error_m=args.gps_error, seed=args.truth_seed, draft_m=args.draft,
        depth_error_m=args.depth_error,
    )  # fmt: skip


def _check_args(args: argparse.Namespace) -> None:
    if not args.time_scale > 0 or args.steps < 1 or args.first_step < 0:
        raise InputError("--time-scale must be > 0, --steps >= 1 and --first-step >= 0")
    if not args.read_window > 0:
        raise InputError(f"--read-window {args.read_window}: must be > 0")
    if not (args.draft >= 0 and args.depth_error > 0):
        raise InputError(f"--draft must be >= 0 m and --depth-error > 0 m, got {args.draft}, "
                         f"{args.depth_error}")  # fmt: skip


def _load_scenario(args: argparse.Namespace) -> Any:
    """The scenario of ``--scenario``, checked to hold ``--first-step`` + ``--steps`` steps."""
    from swarm.flood.scenario import load_scenario

    sc = load_scenario(args.scenario)
    n = round(sc.duration_s / sc.output_dt_s)
    if args.first_step + args.steps > n:
        raise InputError(
            f"--first-step {args.first_step} + --steps {args.steps}: the scenario has {n} steps"
        )
    return sc


def _finish(
    args: argparse.Namespace,
    out: Path,
    sc: Any,
    xi: Any,
    world: Any,
    clock: Any,
    served: dict[str, int],
    bus: Any,
    t0: float,
) -> dict[str, Any]:
    """Write ``world.json``, ``drifters.geojson`` and ``truth.npz`` in ``out``; return the summary."""
    summary = {
        "node": args.id,
        "mission": args.mission,
        "scenario": sc.name,
        "param_truth": xi.tolist(),
        "param_names": list(sc.parameter_names),
        "param_physical": world.params.tolist(),
        "epoch": clock.epoch,
        "time_scale": clock.time_scale,
        "clock_changes": [c.as_json() for c in clock.changes],
        "drifters": len(world.drifters),
        "served": served,
        "bus": bus,
        "seconds": time.time() - t0,
    }
    (out / "world.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "drifters.geojson").write_text(json.dumps(_geojson(world)) + "\n")
    import numpy as np

    # the true depth at the database's steps, for the report's coverage figure (never on the bus)
    np.savez_compressed(out / "truth.npz", depth=world.depth[1:], dx=world.dx, dy=world.dy)
    summary["truth"] = args.truth
    if not args.json:
        print(
            f"world {args.id}: {len(world.drifters)} drifters, {served['reads']} reads", flush=True
        )
    return summary
