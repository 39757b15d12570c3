"""``swarm agent``: one UAV's process.

Opens the bus (an in-process Zenoh router) and runs
:class:`~agents.agent.Agent` until the mission is flown and every event is
acknowledged, or SIGINT / SIGTERM.

Mission time comes from ``--epoch`` / ``--time-scale`` / ``--first-step`` /
``--steps``, or, without ``--epoch``, from the mission clock on the bus
(``swarm/<m>/clock``, served by ``swarm world`` in simulation). Drifters are
read from the simulated world (:class:`~agents.sensors.WorldSensor`); the
vehicle is the simulated point mass.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
import time
from pathlib import Path
from typing import Any

from swarm.errors import InputError

__all__ = ["add_arguments", "run"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm agent``."""
    p.add_argument("--id", required=True, help="agent id, e.g. uav1")
    p.add_argument("--mission", default="demo", help="mission id")
    p.add_argument(
        "--listen", action="append", default=None, help="endpoint, e.g. tcp/0.0.0.0:7448"
    )
    p.add_argument("--connect", action="append", default=None, help="endpoint of a peer")
    p.add_argument("--config", default=None, help="bus settings file (JSON5)")
    p.add_argument(
        "--data-dir", default=None, help="outbox and database folder (default: agent-ID)"
    )
    p.add_argument("--start-cell", required=True, help="row,col on the database grid")
    p.add_argument(
        "--epoch", type=float, default=None, help="unix time of step 0 (default: now + 5 s)"
    )
    p.add_argument("--time-scale", type=float, default=1.0, help="mission s per wall s")
    p.add_argument("--first-step", type=int, default=10, help="database step of planning step 0")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--horizon", type=int, default=2)
    p.add_argument(
        "--clock-timeout", type=float, default=60.0, help="s to wait for the mission clock"
    )
    p.add_argument(
        "--timeout", type=float, default=0.0, help="give up after this many s (0: never)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary on exit")


def _cell(text: str) -> tuple[int, int]:
    try:
        r, c = (int(v) for v in text.split(","))
    except ValueError as exc:
        raise InputError(f"--start-cell {text!r}: expected row,col") from exc
    return r, c


def _vehicle_summary(agent: Any) -> dict[str, Any]:
    v = agent.vehicle
    st = agent.vehicle_status
    out: dict[str, Any] = {"kind": type(v).__name__ if v is not None else None}
    if st is not None:
        out.update(x_m=st.x_m, y_m=st.y_m, battery=st.battery, mode=st.mode)
    if v is not None and hasattr(v, "distance_m"):
        out["distance_m"] = float(v.distance_m)
    return out


def _timing(node: Any, args: argparse.Namespace, stop: threading.Event) -> tuple | None:
    """(epoch, time scale, first step, steps): from the flags, or from the mission clock."""
    from swarm.bus.keys import clock_key
    from swarm.messages import MissionClock

    if args.epoch is not None:
        return args.epoch, args.time_scale, args.first_step, args.steps
    end = time.monotonic() + args.clock_timeout
    while time.monotonic() < end and not stop.is_set():
        for _, msg in node.query(clock_key(args.mission), timeout=2.0):
            if isinstance(msg, MissionClock):
                log.info("agent %s: mission clock from %s: epoch %.3f, x%g, steps %d..%d",
                         args.id, msg.src, msg.epoch, msg.time_scale, msg.first_step,
                         msg.first_step + msg.steps - 1)  # fmt: skip
                return msg.epoch, msg.time_scale, msg.first_step, msg.steps
        stop.wait(0.5)
    return None


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Fly the mission; return the summary."""
    from agents.agent import Agent, AgentConfig
    from agents.sensors import WorldSensor
    from swarm.bus.config import BusConfig
    from swarm.bus.node import BusNode

    bus_cfg = BusConfig.from_args(args.listen, args.connect, args.config)
    start_cell = _cell(args.start_cell)
    stop = threading.Event()

    def _stop(signum: int, _frame: object) -> None:
        log.info("agent %s: signal %d, stopping", args.id, signum)
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    t0 = time.time()
    from swarm.sensing.warmup import warm_up

    log.info("agent %s: planners ready in %.2f s", args.id, warm_up())
    with BusNode(
        bus_cfg, mission=args.mission, node_id=args.id, role="agent", announce=False
    ) as node:
        timing = _timing(node, args, stop)
        if timing is None:
            raise InputError(
                f"no mission clock on the bus within {args.clock_timeout:g} s "
                "(start `swarm world`, or give --epoch)"
            )
        epoch, scale, first, steps = timing
        cfg = AgentConfig(
            agent_id=args.id, start_cell=start_cell,
            data_dir=Path(args.data_dir or f"agent-{args.id}"), epoch=epoch, time_scale=scale,
            first_step=first, steps=steps, horizon=args.horizon,
        )  # fmt: skip
        agent = Agent(node, cfg, WorldSensor(node))
        try:
            agent.start()
            node.announce()
            print(f"agent {args.id}: ready", flush=True)
            while not stop.wait(0.02):
                agent.tick()
                if agent.finished():
                    break
                if args.timeout and time.time() - t0 > args.timeout:
                    log.warning(
                        "agent %s: timeout with %d events queued", args.id, agent.outbox.depth()
                    )
                    break
            summary = {
                "agent": args.id,
                "steps_flown": agent.done_step + 1,
                "queued": agent.outbox.depth(),
                "finished": agent.finished(),
                "estimate_version": agent.estimate.version if agent.estimate else 0,
                "coverage": agent.coverage,
                "late_drops": agent.late_drops,
                "relayed_sent": agent.relayed_sent,
                "link_log": agent.link_log,
                "track": agent.track,
                "vehicle": _vehicle_summary(agent),
                "plans": [
                    {"step": s, "team": team, "cells": cells.tolist()}
                    for s, team, cells in agent.plans
                ],
                "bus": node.counters.snapshot(),
                "bad_messages": node.stats.snapshot(),
                "seconds": time.time() - t0,
            }
        finally:
            agent.close()
    if not args.json:
        print(
            f"agent {args.id}: {summary['steps_flown']} steps, {summary['queued']} queued,"
            f" estimate v{summary['estimate_version']}",
            flush=True,
        )
    return summary
