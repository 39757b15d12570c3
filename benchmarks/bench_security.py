"""What signed payloads and mutual TLS cost per message.

Two parts, in one run:

``codec``
    For each message type an agent or the ground sends often (``AgentState``,
    ``Measurement``, ``Ack``, ``PlanIntent``), the time to encode and decode
    it plain, and the time to seal it (Ed25519 sign) and to open and check it
    (verify, signer's right to the key, src, freshness), each over
    ``--n`` messages: medians and p95 in microseconds. The issue's target is
    the added cost, sign + verify, at p50: <= 0.2 ms.
``bus``
    One-way latency of ``AgentState`` from an agent to the ground over real
    Zenoh sessions on loopback, plain TCP and unsigned against mutual TLS
    and signed, ``--bus-n`` messages each, 5 ms apart: p50, p95 and the
    ratio.

Run::

    python benchmarks/bench_security.py [--n 5000] [--bus-n 2000] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm.bus.config import BusConfig
from swarm.bus.keys import agents_selector, state_key
from swarm.bus.node import BusNode, DecodeStats, decode_on
from swarm.messages import Ack, AgentState, Measurement, Message, PlanIntent, encode
from swarm.security import PayloadSecurity, init_keys

M = "bench"


def _messages() -> dict[str, tuple[str, Message]]:
    now = time.time()
    hdr = {"seq": 1, "time": now, "mission": M}
    return {
        "AgentState": (state_key(M, "uav1"), AgentState(
            src="uav1", **hdr, agent="uav1", x_m=1012.5, y_m=733.1, alt_m=50.0, vx_mps=8.1,
            vy_mps=-2.2, battery=0.81, mode="transit", link="direct", estimate_version=12,
            queue_depth=0, plan_step=7, lat_deg=34.33, lon_deg=-118.29)),
        "Measurement": (f"swarm/{M}/agent/uav1/measurement", Measurement(
            src="uav1", **hdr, measurement_id="uav1-m7", drop_id="uav1-d7", drifter_id="uav1-s7",
            agent="uav1", step=7, cell=(25, 17), x_m=701.2, y_m=765.0, velocity=(0.41, -0.03),
            error_bound=(0.05, 0.05), measured_at=now)),
        "Ack": (f"swarm/{M}/ground/ack/uav1", Ack(
            src="ground", **hdr, agent="uav1", kind="measurement", ids=("uav1-m7",))),
        "PlanIntent": (f"swarm/{M}/agent/uav1/plan", PlanIntent(
            src="uav1", **hdr, agent="uav1", estimate_version=12, first_step=8,
            cells=np.array([[25, 17], [24, 20]]), drop_times=np.array([now + 3, now + 6]),
            route=np.array([[700.0, 765.0], [760.0, 735.0], [820.0, 735.0]], np.float32))),
    }  # fmt: skip


def _us(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {"p50": round(float(np.median(a)), 1), "p95": round(float(np.percentile(a, 95)), 1)}


def bench_codec(keys: Path, n: int) -> dict[str, Any]:
    def sec(node: str, role: str) -> PayloadSecurity:
        return PayloadSecurity.from_settings(
            {"key": str(keys / node / "sign.key"), "roster": str(keys / "roster.json")},
            mission=M, node_id=node, role=role,
        )  # fmt: skip

    signers = {"uav1": sec("uav1", "agent"), "ground": sec("ground", "ground")}
    receiver = sec("uav2", "agent")
    out: dict[str, Any] = {}
    for name, (key, msg) in _messages().items():
        s = signers[msg.src]
        enc, dec, seal, check, size = [], [], [], [], 0
        stats = DecodeStats()
        for _ in range(n):
            t0 = time.perf_counter()
            payload = encode(msg)
            t1 = time.perf_counter()
            sealed = s.seal(key, payload)
            t2 = time.perf_counter()
            plain_msg = decode_on(key, payload, stats)
            t3 = time.perf_counter()
            got = decode_on(key, sealed, stats, security=receiver)
            t4 = time.perf_counter()
            assert plain_msg is not None and got is not None
            enc.append(t1 - t0)
            seal.append(t2 - t1)
            dec.append(t3 - t2)
            # opening costs the decode too: the security part is the difference
            check.append((t4 - t3) - (t3 - t2))
            size = len(sealed) - len(payload)
        added = [a + b for a, b in zip(seal, check, strict=True)]
        out[name] = {
            "bytes": len(encode(msg)), "envelope_bytes": size, "encode_us": _us(enc),
            "decode_us": _us(dec), "sign_us": _us(seal), "verify_us": _us(check),
            "added_us": _us(added),
        }  # fmt: skip
    return out


def bench_bus(keys: Path, n: int) -> dict[str, Any]:
    import socket

    def free_ports(n: int) -> list[int]:
        socks = [socket.socket() for _ in range(n)]
        for sk in socks:
            sk.bind(("127.0.0.1", 0))
        ports = [sk.getsockname()[1] for sk in socks]
        for sk in socks:
            sk.close()
        return ports

    res: dict[str, Any] = {}
    for mode in ("plain", "secure"):
        (port,) = free_ports(1)
        proto = "tls" if mode == "secure" else "tcp"

        def cfg(node: str, listen: bool, port: int = port, proto: str = proto) -> BusConfig:
            ep = [f"{proto}/127.0.0.1:{port}"]
            file = keys / node / "bus.json5" if proto == "tls" else None
            return BusConfig.from_args(ep if listen else [], [] if listen else ep, file)

        lags: list[float] = []
        done = threading.Event()

        def on_state(
            _k: str, msg: Message, lags: list[float] = lags, done: threading.Event = done
        ) -> None:
            lags.append(time.time() - msg.time)
            if len(lags) >= n:
                done.set()

        with BusNode(cfg("ground", True), mission=M, node_id="ground", role="ground") as g:
            g.subscribe(agents_selector(M, "state"), on_state, reliable=False)
            with BusNode(cfg("uav1", False), mission=M, node_id="uav1", role="agent") as a:
                end = time.time() + 10
                while a.link_state("ground") != "direct" and time.time() < end:
                    time.sleep(0.05)
                time.sleep(0.5)
                _, base = _messages()["AgentState"]
                for i in range(n + 50):
                    msg = AgentState(**{**base.__dict__, "seq": i + 1, "time": time.time()})
                    a.publish(state_key(M, "uav1"), msg)
                    time.sleep(0.005)
                    if done.is_set():
                        break
                done.wait(5)
        kept = lags[50:] if len(lags) > 100 else lags
        res[mode] = {"received": len(lags), "lag_us": _us(kept), "dropped": g.stats.total}
    res["ratio_p50"] = round(res["secure"]["lag_us"]["p50"] / res["plain"]["lag_us"]["p50"], 2)
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=5000, help="messages per type (codec part)")
    p.add_argument("--bus-n", type=int, default=2000, help="messages per mode (bus part)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        keys = Path(tmp) / "keys"
        init_keys(keys, M, {"ground": "ground", "uav1": "agent", "uav2": "agent"})
        codec = bench_codec(keys, args.n)
        bus = bench_bus(keys, args.bus_n) if args.bus_n > 0 else None
    result = {"codec": codec, "bus": bus, "target_added_p50_us": 200.0,
              "met": all(v["added_us"]["p50"] <= 200.0 for v in codec.values())}  # fmt: skip
    if args.json:
        print(json.dumps(result))
        return 0 if result["met"] else 1
    print(f"signed payloads, {args.n} messages per type (us; p50 / p95)")
    print(f"{'message':<12} {'bytes':>6} {'+env':>5} {'encode':>13} {'decode':>13} "
          f"{'sign':>13} {'verify':>13} {'added':>13}")  # fmt: skip
    for name, r in codec.items():

        def f(d: dict[str, float]) -> str:
            return f"{d['p50']:6.1f} /{d['p95']:6.1f}"

        print(f"{name:<12} {r['bytes']:>6} {r['envelope_bytes']:>5} {f(r['encode_us']):>13} "
              f"{f(r['decode_us']):>13} {f(r['sign_us']):>13} {f(r['verify_us']):>13} "
              f"{f(r['added_us']):>13}")  # fmt: skip
    worst = max(r["added_us"]["p50"] for r in codec.values())
    print(f"added per message (sign + verify), worst p50: {worst:.1f} us; target <= 200 us: "
          f"{'met' if result['met'] else 'NOT met'}")  # fmt: skip
    if bus is not None:
        print(
            f"\nAgentState one-way over Zenoh on loopback, {args.bus_n} messages, 5 ms apart (us)"
        )
        for mode in ("plain", "secure"):
            r = bus[mode]
            print(f"  {mode + (' (tcp, unsigned)' if mode == 'plain' else ' (mutual TLS, signed)'):<26}"
                  f" p50 {r['lag_us']['p50']:7.1f}  p95 {r['lag_us']['p95']:7.1f}  "
                  f"received {r['received']}  dropped {r['dropped']}")  # fmt: skip
        print(f"  ratio secure / plain at p50: {bus['ratio_p50']}")
    return 0 if result["met"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
