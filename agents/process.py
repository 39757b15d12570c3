"""``swarm agent``: one UAV's process.

Opens the bus (an in-process Zenoh router) and runs
:class:`~agents.agent.Agent` until the mission is flown and every event is
acknowledged, or SIGINT / SIGTERM. The vehicle backend here is the
simulator: a sensor reading the flood model at hidden parameters
(``--truth-seed``); the MAVLink backend comes with the mission-run issue.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
import time
import zlib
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
    p.add_argument("--scenario", default="canyon", help="scenario of the simulated world")
    p.add_argument("--truth-seed", type=int, default=0, help="seed of the hidden parameters")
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


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Fly the mission; return the summary."""
    from agents.agent import Agent, AgentConfig, SimSensor
    from swarm.bus.config import BusConfig
    from swarm.bus.node import BusNode
    from swarm.flood.scenario import load_scenario
    from swarm.sim import hidden_parameters

    bus_cfg = BusConfig.from_args(args.listen, args.connect, args.config)
    k = len(load_scenario(args.scenario).priors)
    sensor = SimSensor(
        args.scenario, hidden_parameters(args.truth_seed, k), seed=zlib.crc32(args.id.encode())
    )
    cfg = AgentConfig(
        agent_id=args.id,
        start_cell=_cell(args.start_cell),
        data_dir=Path(args.data_dir or f"agent-{args.id}"),
        epoch=args.epoch if args.epoch is not None else time.time() + 5.0,
        time_scale=args.time_scale,
        first_step=args.first_step,
        steps=args.steps,
        horizon=args.horizon,
    )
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
        agent = Agent(node, cfg, sensor)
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
