"""Codec benchmark: encode and decode of the bus messages (:mod:`swarm.messages`).

Cases:

``agent_state``
    One :class:`~swarm.messages.AgentState` (the >= 2 Hz telemetry).
``flood_estimate``
    One :class:`~swarm.messages.FloodEstimate` of 20 steps on a 50 x 50 grid
    with 4 parameters: depth float32 (20, 50, 50), velocity float32
    (20, 50, 50, 2), flooded bool (20, 50, 50).

Each operation (``encode``, ``decode`` with full validation, and the round
trip ``decode(encode(m))``) is timed call by call with ``time.perf_counter_ns``
after a warm-up; reported: the median and the 90th percentile, microseconds,
and the payload size over the median time, MB/s (10^6 bytes per second).
Context: the bus target is an event latency, agent publish -> ground
handler, codec included, of p50 <= 1 ms.

Run: ``python benchmarks/bench_codec.py [--repeat N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from swarm.messages import AgentState, FloodEstimate, Message, decode, encode

#: Budget of the whole event path (publish -> handler), p50, microseconds.
EVENT_P50_BUDGET_US = 1000.0


def agent_state() -> AgentState:
    return AgentState(
        src="uav-1",
        seq=12345,
        time=time.time(),
        mission="bench",
        agent="uav-1",
        x_m=1234.5,
        y_m=-567.25,
        alt_m=60.0,
        vx_mps=8.5,
        vy_mps=-2.0,
        battery=0.73,
        mode="transit",
        link="direct",
        estimate_version=4,
        queue_depth=1,
        plan_step=7,
        lat_deg=34.2,
        lon_deg=-77.95,
    )


def flood_estimate(t: int = 20, ny: int = 50, nx: int = 50, k: int = 4) -> FloodEstimate:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(k, k))
    return FloodEstimate(
        src="ground",
        seq=3,
        time=time.time(),
        mission="bench",
        version=3,
        database_sha256="0" * 64,
        param_names=tuple(f"p{i}" for i in range(k)),
        xi=rng.normal(size=k),
        cov=a @ a.T,
        lower=-np.ones(k),
        upper=np.ones(k),
        first_step=2,
        depth=rng.random((t, ny, nx), dtype=np.float32),
        velocity=rng.normal(size=(t, ny, nx, 2)).astype(np.float32),
        flooded=rng.random((t, ny, nx)) > 0.5,
        n_measurements=8,
    )


def _times_us(fn: Callable[[], Any], repeat: int) -> list[float]:
    for _ in range(max(3, repeat // 20)):
        fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        fn()
        out.append((time.perf_counter_ns() - t0) / 1e3)
    return out


def bench(msg: Message, repeat: int) -> dict[str, Any]:
    """Time encode, decode and the round trip of one message."""
    payload = encode(msg)
    cls = type(msg)
    assert decode(payload, cls) == msg
    ops: dict[str, Callable[[], Any]] = {
        "encode": lambda: encode(msg),
        "decode": lambda: decode(payload, cls),
        "round_trip": lambda: decode(encode(msg), cls),
        # the floor: MessagePack alone on the same payload (no validation)
        "msgpack_unpack": lambda: msgpack.unpackb(payload, raw=False),
    }
    rows = {}
    for op, fn in ops.items():
        ts = _times_us(fn, repeat)
        med = statistics.median(ts)
        rows[op] = {
            "median_us": med,
            "p90_us": statistics.quantiles(ts, n=10)[-1],
            "mb_per_s": len(payload) / med if med > 0 else float("inf"),
        }
    return {"type": cls.TAG, "payload_bytes": len(payload), "ops": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=2000, help="timed calls per small operation")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    if args.repeat < 10:
        ap.error("--repeat: expected >= 10")
    cases = [
        ("agent_state", agent_state(), args.repeat),
        ("flood_estimate 20x50x50", flood_estimate(), max(10, args.repeat // 10)),
    ]
    results = [{"case": name, **bench(msg, n)} for name, msg, n in cases]
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "msgpack": ".".join(map(str, msgpack.version)),
        "machine": platform.machine(),
        "event_p50_budget_us": EVENT_P50_BUDGET_US,
    }
    if args.json:
        json.dump({"meta": meta, "results": results}, sys.stdout, indent=2)
        print()
        return 0
    print(f"{'case':<24} {'bytes':>8} {'op':<15} {'median us':>10} {'p90 us':>9} {'MB/s':>8}")
    print("-" * 79)
    for r in results:
        for i, (op, row) in enumerate(r["ops"].items()):
            case, size = (r["case"], str(r["payload_bytes"])) if i == 0 else ("", "")
            print(
                f"{case:<24} {size:>8} {op:<15} {row['median_us']:>10.1f} "
                f"{row['p90_us']:>9.1f} {row['mb_per_s']:>8.1f}"
            )
    rt = results[0]["ops"]["round_trip"]["median_us"]
    print(
        f"AgentState round trip: {rt:.1f} us = {100 * rt / EVENT_P50_BUDGET_US:.1f} % "
        f"of the {EVENT_P50_BUDGET_US:.0f} us event budget (p50)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
