"""Measurements over a lossy radio link: delivered once, and how late (issue #18's target).

A ground :class:`~swarm.bus.node.BusNode` and an agent ``BusNode``, each in its own OS
process on loopback; the agent reaches the ground only through a
:class:`swarm.bus.linkemu.LinkEmulator`: ``--rate-mbit`` (10), ``--delay-ms`` (20) each
way and ``--loss-pct`` (10) of the segments lost (Gilbert model, ``--burst`` 1), each loss
costing a retransmission timeout (200 ms + the round trip, doubling). The agent publishes
``--n`` reliable ``DropEvent`` (the channel measurements travel on) every ``--period-ms``,
each with its own id; the ground records every one it handles, with the one-way latency
(both processes share ``CLOCK_REALTIME``).

Measured: the share of ids delivered, the duplicates (an id handled twice), and the latency
median and p99. Anchor, in the same run: the same over the same emulator without losses.
Target (#18): 100 % delivered once, p99 <= 2 s.

``--protos tls,quic`` runs the same over each protocol, with the mission's keys (``swarm
keys init``: mutual TLS and signed payloads; ``tcp`` and ``udp`` run without): ``tcp/`` and
``tls/`` through the TCP-mode emulator (which *models* TCP's retransmission timeouts),
``quic/`` and ``udp/`` through the datagram mode
(:class:`swarm.bus.linkemu_udp.DatagramEmulator`: datagrams really lost, QUIC's own loss
recovery at work; ``--reorder-pct`` holds a share back). ``--matrix 0,5,10,20 --bursts
1,3`` runs every loss with every burst (0 % once) instead of the anchor and one.

Usage::

    python benchmarks/bench_lossy_link.py [--n 600] [--loss-pct 10] [--json]
    python benchmarks/bench_lossy_link.py --protos tls,quic --matrix 0,5,10,20 --bursts 1,3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from swarm.bus.config import BusConfig
from swarm.bus.keys import agents_selector, drop_key
from swarm.bus.linkemu import LinkEmulator
from swarm.bus.linkemu_udp import DatagramEmulator
from swarm.bus.node import BusNode, SequenceCounter
from swarm.messages import DropEvent, Message
from swarm.security import init_keys

M = "bench"
#: Protocols over UDP (the datagram emulator); udp/ and tcp/ run without the keys.
DATAGRAM = ("udp", "quic")
WAIT = 60.0


def _free_port(proto: str = "tcp") -> int:
    import socket

    kind = socket.SOCK_DGRAM if proto in DATAGRAM else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _config(spec: dict[str, Any], node: str, *, listen: bool) -> BusConfig:
    """``node``'s bus settings: its ``bus.json5`` of the mission's keys when there are."""
    ep = [f"{spec['proto']}/{spec.get('host', '127.0.0.1')}:{spec['port']}"]
    keys = spec.get("keys")
    path = None if keys is None else Path(keys) / node / "bus.json5"
    base = {"lease_ms": spec.get("lease_ms", 1000)}
    return BusConfig.from_args(ep if listen else [], [] if listen else ep, path, base=base,
                               environ={})  # fmt: skip


def spawn(
    role: str, spec: dict[str, Any], wrap: Callable[[list[str]], list[str]] | None = None
) -> subprocess.Popen[str]:
    """This script as the ``role`` child (``wrap`` turns its argv into, e.g., a netns exec)."""
    argv = [sys.executable, str(Path(__file__).resolve()), "--child", role, json.dumps(spec)]
    return subprocess.Popen(
        argv if wrap is None else wrap(argv),
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip


def read_line(proc: subprocess.Popen[str]) -> dict[str, Any]:
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError(f"child exited: {proc.stderr.read() if proc.stderr else ''}")
    out: dict[str, Any] = json.loads(line)
    return out


def _say(**report: Any) -> None:
    print(json.dumps(report), flush=True)


def _ground(spec: dict[str, Any]) -> None:
    got: list[tuple[str, float]] = []

    def on_drop(key: str, msg: Message) -> None:
        assert isinstance(msg, DropEvent)
        got.append((msg.drop_id, time.time() - msg.time))

    cfg = _config(spec, "ground", listen=True)
    with BusNode(cfg, mission=M, node_id="ground", role="ground", announce=False) as node:
        node.subscribe(agents_selector(M, "drop"), on_drop, reliable=True)
        node.announce()
        drops, stop = [0], threading.Event()

        def watch() -> None:  # count the direct link's losses (a lease ran out)
            was = False
            while not stop.wait(0.02):
                now = node.link_state("uav-1") == "direct"
                drops[0] += was and not now
                was = now

        threading.Thread(target=watch, daemon=True).start()
        _say(ready=True)
        for line in sys.stdin:
            if line.strip() == "report":
                _say(got=got, link_drops=drops[0])
        stop.set()


def _agent(spec: dict[str, Any]) -> None:
    cfg = _config(spec, "uav-1", listen=False)
    with BusNode(cfg, mission=M, node_id="uav-1", role="agent") as node:
        if not node.links.wait_alive("ground", timeout=WAIT):
            raise SystemExit("the ground station never appeared")
        key, seq = drop_key(M, "uav-1"), SequenceCounter()
        period, t_next = spec["period_s"], time.perf_counter()
        for i in range(spec["n"]):
            t_next += period
            time.sleep(max(0.0, t_next - time.perf_counter()))
            t = time.time()
            node.publish_reliable(key, DropEvent(
                src="uav-1", seq=seq(), time=t, mission=M, drop_id=f"uav-1-{i}",
                drifter_id=f"d-{i}", agent="uav-1", step=2, x_m=10.0, y_m=20.0, cell=(3, 4),
                dropped_at=t,
            ))  # fmt: skip
        _say(sent=spec["n"])
        sys.stdin.read()  # stay up (the reliable cache) until the parent is done


def _link(args: argparse.Namespace, proto: str, port: int, loss: float, burst: float) -> Any:
    """The emulated radio in front of ``port``: the datagram mode for quic/."""
    kw = {"rate_bps": args.rate_mbit * 1e6, "delay_s": args.delay_ms / 1000, "loss": loss,
          "burst": burst, "seed": args.seed}  # fmt: skip
    if proto in DATAGRAM:
        return DatagramEmulator(("127.0.0.1", port), reorder=args.reorder_pct / 100, **kw)
    return LinkEmulator(("127.0.0.1", port), **kw)


def _lost_sent(stats: dict[str, int]) -> tuple[int, int]:
    """(lost, sent) transmissions: TCP segments, or datagrams both ways."""
    if "segments_sent" in stats:
        return stats["segments_lost"], stats["segments_sent"]
    return stats["lost"], stats["received_up"] + stats["received_down"]


def collect(ground: subprocess.Popen[str], n: int) -> dict[str, Any]:
    """The ground's report once it has ``n`` ids, or :data:`WAIT` s after the agent's end."""
    deadline = time.monotonic() + WAIT
    while True:
        assert ground.stdin is not None
        ground.stdin.write("report\n")
        ground.stdin.flush()
        report = read_line(ground)
        if len({i for i, _ in report["got"]}) >= n or time.monotonic() > deadline:
            return report
        time.sleep(0.5)


def stop(procs: list[subprocess.Popen[str]]) -> None:
    """Close the children's stdin (they exit), then kill the groups of those that did not."""
    for p in reversed(procs):
        if p.stdin:
            p.stdin.close()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, 9)
            p.wait(5)


def summary(
    report: dict[str, Any], n: int, *, proto: str, loss: float, burst: float,
    lost_sent: tuple[int, int], connections: int | None,
) -> dict[str, Any]:  # fmt: skip
    """One row of figures out of the ground's report."""
    got = report["got"]
    ids = [i for i, _ in got]
    lat = np.asarray([s for _, s in got])
    return {
        "proto": proto,
        "burst": burst,
        "loss_pct": 100 * loss,
        "sent": n,
        "delivered": len(set(ids)),
        "duplicates": len(ids) - len(set(ids)),
        "once": sum(1 for c in Counter(ids).values() if c == 1),
        "latency_p50_s": float(np.median(lat)) if lat.size else None,
        "latency_p99_s": float(np.percentile(lat, 99)) if lat.size else None,
        "latency_max_s": float(lat.max()) if lat.size else None,
        "segments_sent": lost_sent[1],
        "segments_lost": lost_sent[0],
        "link_drops": report["link_drops"],
        "connections": connections,
    }


def run_once(
    args: argparse.Namespace, loss: float, proto: str = "tcp", burst: float = 1.0,
    keys: str | None = None,
) -> dict[str, Any]:  # fmt: skip
    port = _free_port(proto)
    ground = spawn(
        "ground", {"port": port, "proto": proto, "keys": keys, "lease_ms": args.lease_ms}
    )
    procs = [ground]
    try:
        read_line(ground)
        with _link(args, proto, port, loss, burst) as link:
            agent = spawn("agent", {"port": link.port, "proto": proto, "keys": keys, "n": args.n,
                                    "period_s": args.period_ms / 1000,
                                    "lease_ms": args.lease_ms})  # fmt: skip
            procs.append(agent)
            read_line(agent)
            report = collect(ground, args.n)
            stats = link.stats()
    finally:
        stop(procs)
    conns = stats["accepted"] if "accepted" in stats else stats["flows"]
    return summary(report, args.n, proto=proto, loss=loss, burst=burst,
                   lost_sent=_lost_sent(stats), connections=conns)  # fmt: skip


def _cases(args: argparse.Namespace) -> list[tuple[str, float, float]]:
    """(protocol, loss share, burst) of each run, in order."""
    protos = [x.strip() for x in args.protos.split(",") if x.strip()]
    if args.matrix is None:
        losses, bursts = [0.0, args.loss_pct], [args.burst]
    else:
        losses = [float(x) for x in args.matrix.split(",")]
        bursts = [float(x) for x in (args.bursts or str(args.burst)).split(",")]
    return [(proto, loss / 100, b) for proto in protos for loss in losses
            for b in (bursts if loss else [1.0])]  # fmt: skip


def print_table(rows: list[dict[str, Any]], lost: str = "lost/sent") -> None:
    """The rows as the docs show them; "target": 100 % once and p99 <= 2 s."""
    print(
        f"proto  loss %  burst  once       dup  p50 s   p99 s   max s   drops conns  {lost}  target"
    )
    for r in rows:
        met = r["once"] == r["sent"] and (r["latency_p99_s"] or 99.0) <= 2.0
        print(
            f"{r['proto']:5s}  {r['loss_pct']:6.1f}  {r['burst']:5g}  {r['once']:4d}/{r['sent']:<4d}"
            f"  {r['duplicates']:3d}  {_fmt(r['latency_p50_s'])}   {_fmt(r['latency_p99_s'])}"
            f"   {_fmt(r['latency_max_s'])}   {r['link_drops']:5d} {'-' if r['connections'] is None else r['connections']:>5}"
            f"  {r['segments_lost']}/{r['segments_sent']}  {'met' if met else 'missed'}"
        )


def _fmt(x: float | None) -> str:
    return "  -  " if x is None else f"{x:.3f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=600, help="drop events published")
    p.add_argument("--period-ms", type=float, default=50.0, help="one event every ... ms")
    p.add_argument("--rate-mbit", type=float, default=10.0)
    p.add_argument("--delay-ms", type=float, default=20.0)
    p.add_argument("--loss-pct", type=float, default=10.0)
    p.add_argument("--burst", type=float, default=1.0)
    p.add_argument("--protos", default="tcp", help="comma-separated: tcp, udp, tls, quic")
    p.add_argument("--matrix", help="loss percentages to run, e.g. 0,5,10,20")
    p.add_argument("--bursts", help="with --matrix: bursts to run each loss with, e.g. 1,3")
    p.add_argument("--reorder-pct", type=float, default=0.0, help="quic/: datagrams held back")
    p.add_argument("--lease-ms", type=int, default=1000, help="the bus's lease (BusConfig)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true")
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        {"ground": _ground, "agent": _agent}[args.child[0]](json.loads(args.child[1]))
        return 0
    cases = _cases(args)
    if bad := sorted({c[0] for c in cases} - {"tcp", "udp", "tls", "quic"}):
        p.error(f"--protos: {', '.join(bad)} not one of tcp, udp, tls, quic")
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        keys = None
        if any(c[0] in ("tls", "quic") for c in cases):
            keys = str(Path(tmp) / "keys")
            init_keys(keys, M, {"ground": "ground", "uav-1": "agent"})
        for proto, loss, burst in cases:
            row = run_once(
                args, loss, proto, burst, keys=keys if proto in ("tls", "quic") else None
            )
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    out = {"rows": rows, "load": [load0, os.getloadavg()], "target": "100 % once, p99 <= 2 s"}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(
        f"{args.n} reliable DropEvents every {args.period_ms:g} ms over {args.rate_mbit:g} "
        f"Mbit/s + {args.delay_ms:g} ms; load {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}"
    )
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
