"""The lossy-link benchmark with real kernel packet loss: real TCP (tls/) against real QUIC.

The cross-check of ``bench_lossy_link.py`` without its emulators: the ground and the agent
run in two network namespaces joined by a veth (``tests/integration/netns.py``), and an
nftables rule on the agent's end drops a share of the packets at random, both ways
(``numgen random mod 100 < PCT drop``: independent losses; ``--bursts 3``: three packets
in a row out of every ``300 / PCT``, ``numgen inc``). The kernel's own
TCP (RTO, tail-loss probes, RACK) and QUIC's loss recovery (in Zenoh's quinn) repair the
losses; nothing is modelled. This kernel has no netem, so there is no delay and no rate
limit: the round trip is the veth's (about 0.1 ms), not a radio's 40 ms, which favours
the protocol whose timers scale with the round trip.

The workload and the figures are those of ``bench_lossy_link.py`` (600 reliable
``DropEvent`` every 50 ms, the mission's keys), plus the packets the rule saw and dropped.
Needs root, ``ip`` and ``nft``; says why in one line and exits 2 otherwise.

Usage (from the repository root)::

    python benchmarks/bench_lossy_netns.py [--n 600] [--matrix 0,10,20] [--bursts 1,3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]  # the repo's tests/ and its siblings

import bench_lossy_link as lossy  # noqa: E402

from swarm.security import init_keys  # noqa: E402
from tests.integration.netns import Netns, unavailable  # noqa: E402

SUBNET = "10.77.18.0/30"  # g: 10.77.18.1, a: 10.77.18.2
TABLE = "floodswarm_loss"
PORT = 7447


def _drop_rule(net: Netns, pct: float, burst: int) -> None:
    """Drop ``pct`` % of the packets in and out of the agent's interface (counted): at
    random, or with ``burst`` > 1 ``burst`` packets in a row out of every ``100 burst / pct``
    (nftables has no Gilbert chain: periodic bursts of exactly that length)."""
    ifname = net.iface("a", "g")
    if burst == 1:
        draw = f"numgen random mod 100 < {int(pct)}"
    else:
        period = round(100 * burst / pct)
        draw = f"numgen inc mod {period} < {burst}"
    chains = "".join(
        f"  chain {hook} {{ type filter hook {hook} priority -300; policy accept;"
        f' {"iif" if hook == "input" else "oif"}name "{ifname}" counter'
        f" {draw} counter drop; }}\n"
        for hook in ("input", "output")
    )
    net.exec("a", ["nft", "-f", "-"], input_text=f"table inet {TABLE} {{\n{chains}}}\n")


def _counters(net: Netns) -> tuple[int, int]:
    """(dropped, seen) packets of the rule, both ways; then the rule is deleted."""
    out = net.exec("a", ["nft", "list", "table", "inet", TABLE])
    seen = dropped = 0
    for line in out.splitlines():
        n = [int(x) for x in re.findall(r"counter packets (\d+)", line)]
        if len(n) == 2:
            seen, dropped = seen + n[0], dropped + n[1]
    net.exec("a", ["nft", "delete", "table", "inet", TABLE])
    return dropped, seen


def run_once(
    net: Netns, args: argparse.Namespace, pct: float, burst: int, proto: str, keys: str
) -> dict[str, Any]:
    _drop_rule(net, pct, burst if pct else 1)
    spec = {"port": PORT, "proto": proto, "keys": keys, "host": net.address("g", "a"),
            "lease_ms": args.lease_ms}  # fmt: skip
    procs = []
    try:
        ground = lossy.spawn("ground", spec, wrap=lambda argv: net.command("g", argv))
        procs.append(ground)
        lossy.read_line(ground)
        agent = lossy.spawn(
            "agent", {**spec, "n": args.n, "period_s": args.period_ms / 1000},
            wrap=lambda argv: net.command("a", argv),
        )  # fmt: skip
        procs.append(agent)
        lossy.read_line(agent)
        got = lossy.collect(ground, args.n)
    finally:
        lossy.stop(procs)
        dropped, seen = _counters(net)
    return lossy.summary(got, args.n, proto=proto, loss=pct / 100, burst=float(burst),
                         lost_sent=(dropped, seen), connections=None)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=600, help="drop events published")
    p.add_argument("--period-ms", type=float, default=50.0, help="one event every ... ms")
    p.add_argument("--matrix", default="0,10,20", help="loss percentages (integers)")
    p.add_argument("--bursts", default="1", help="burst lengths, e.g. 1,3 (>1: periodic)")
    p.add_argument("--protos", default="tls,quic", help="comma-separated: tls, quic")
    p.add_argument("--lease-ms", type=int, default=1000, help="the bus's lease (BusConfig)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    why = unavailable()
    if why is not None:
        print(f"bench_lossy_netns: {why}", file=sys.stderr)
        return 2
    protos = [x.strip() for x in args.protos.split(",") if x.strip()]
    if bad := sorted(set(protos) - {"tls", "quic"}):
        p.error(f"--protos: {', '.join(bad)} not one of tls, quic")
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp, Netns() as net:
        keys = str(Path(tmp) / "keys")
        init_keys(keys, lossy.M, {"ground": "ground", "uav-1": "agent"})
        net.add_host("g")
        net.add_host("a")
        net.link("g", "a", SUBNET)
        for pct in (float(x) for x in args.matrix.split(",")):
            for burst in [int(b) for b in args.bursts.split(",")] if pct else [1]:
                for proto in protos:
                    rows.append(run_once(net, args, pct, burst, proto, keys))
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({"rows": rows, "load": [load0, os.getloadavg()]}, indent=2))
        return 0
    print(
        f"{args.n} reliable DropEvents every {args.period_ms:g} ms over a veth with kernel "
        f"random drop (no delay, no rate limit); load {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}"
    )
    lossy.print_table(rows, "packets dropped/seen")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
