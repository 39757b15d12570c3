"""A 200 x 200 flood estimate to an agent over a lossy radio link: chunked against one sample.

Issue #18's target: the Big Tujunga estimate (200 x 200 cells, 20 steps, the local surrogate
of 6 steps and 4 parameters, about 25 MB as one sample) reaches an agent over 10 Mbit/s,
20 ms each way and 10 % of the segments lost in <= 10 s, chunked.

The estimate is the ground's on the bundled ``bigtujunga`` scenario at the prior mean: the
flood model's local fit there (:func:`swarm.sensing.posterior.fit_local`, 9 model runs) with
the placeholder :class:`~swarm.sensing.posterior.ModelError`, as
:meth:`ground_station.estimator.PosteriorEstimator.fields` publishes it; it is computed once
and kept in ``--cache``.

A ground :class:`~swarm.bus.node.BusNode` and an agent ``BusNode``, each in its own OS
process on loopback; the agent reaches the ground only through a
:class:`swarm.bus.linkemu.LinkEmulator` (``--rate-mbit``, ``--delay-ms``, ``--loss-pct``,
``--burst``). Measured, from the moment the ground has the estimate (before packing) to
the one the agent's handler holds it (both processes share ``CLOCK_REALTIME``):

* **chunked** (``--runs`` times, median): packed (:mod:`swarm.messages.packing`), served
  in 256 KiB chunks and announced; the agent's :class:`~swarm.bus.estimates.EstimateReceiver`
  fetches it;
* **one sample** (``--anchor-runs`` times, the anchor): today's reliable publish of the
  whole :class:`~swarm.messages.FloodEstimate` on ``ground/estimate``, given ``--wait`` s;
* **cut**: one chunked run whose link is cut ``--cut-at`` s after the publish for
  ``--cut-s`` s, then restored: the time, and the chunk bytes the ground sent more than
  once (resume keeps what arrived).

Usage::

    python benchmarks/bench_estimate_transfer.py [--runs 5] [--anchor-runs 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from swarm.bus.config import BusConfig
from swarm.bus.estimates import EstimateReceiver
from swarm.bus.keys import (
    estimate_announce_key,
    estimate_chunk_key,
    estimate_chunks_selector,
    estimate_key,
)
from swarm.bus.linkemu import LinkEmulator
from swarm.bus.node import BusNode, SequenceCounter
from swarm.bus.transfer import ESTIMATE_CHUNK_BYTES, ChunkServer, estimate_chunks
from swarm.messages import FloodEstimate, Message, encode
from swarm.messages.packing import pack_estimate, unpack_estimate

M = "bench"
CACHE = Path(os.environ.get("TMPDIR", "/tmp")) / "floodswarm-bench" / "bigtujunga-estimate.npz"


# ----------------------------------------------------------------------------- the estimate


def build_fields(cache: Path) -> dict[str, Any]:
    """The Big Tujunga estimate's arrays (module docstring), from ``cache`` when it is there."""
    if cache.exists():
        with np.load(cache) as z:
            return {k: z[k] for k in z.files}
    from swarm.flood.scenario import load_scenario
    from swarm.sensing.posterior import ModelError, fields_function, fit_local

    scenario = load_scenario("bigtujunga")
    k = len(scenario.priors)
    fit = fit_local(fields_function(scenario, workers=2), np.zeros(k), np.eye(k))
    local = fit.surrogate(np.zeros(k), ModelError(), first=0, steps=6)
    out = {
        "depth": np.maximum(fit.values[..., 2], 0.0).astype(np.float32),
        "velocity": fit.values[..., :2].astype(np.float32),
        "local_jacobian": local.jac.astype(np.float32),
        "local_error": local.error.astype(np.float32),
        "names": np.array(scenario.parameter_names),
    }
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **out)  # type: ignore[arg-type]  # (numpy stubs: savez keywords)
    return out


def make_estimate(f: dict[str, Any], seq: int) -> FloodEstimate:
    k = f["local_jacobian"].shape[-1]
    return FloodEstimate(
        src="ground", seq=seq, time=time.time(), mission=M, version=1, database_sha256="0" * 64,
        param_names=tuple(str(n) for n in f["names"]), xi=np.zeros(k), cov=np.eye(k),
        lower=-4 * np.ones(k), upper=4 * np.ones(k), first_step=0, depth=f["depth"],
        velocity=f["velocity"], flooded=f["depth"] > 0.05, n_measurements=0,
        local_jacobian=f["local_jacobian"], local_error=f["local_error"],
    )  # fmt: skip


# ----------------------------------------------------------------------------- children


class CountingServer(ChunkServer):
    """The ground's chunk server, counting the chunk bytes it sends."""

    sent_bytes = 0
    sent_chunks = 0

    def _answer(self, asked: str, request: Message | None) -> Iterator[tuple[str, Message]]:
        for key, chunk in super()._answer(asked, request):
            self.sent_bytes += len(getattr(chunk, "data", b""))
            self.sent_chunks += 1
            yield key, chunk


def _say(**report: Any) -> None:
    print(json.dumps(report), flush=True)


def _ground(spec: dict[str, Any]) -> None:
    fields = build_fields(Path(spec["cache"]))
    cfg = BusConfig(listen=[f"tcp/127.0.0.1:{spec['port']}"])
    with BusNode(cfg, mission=M, node_id="ground", role="ground", announce=False) as node:
        server = CountingServer(node, estimate_chunks_selector(M), estimate_chunk_key, keep=2)
        node.announce()
        _say(ready=True)
        seq = SequenceCounter()
        for line in sys.stdin:
            if line.strip() == "publish":
                est = make_estimate(fields, seq())
                t0 = time.time()
                if spec["mode"] == "sample":
                    node.publish_reliable(estimate_key(M), est)
                    _say(t0=t0, payload=len(encode(est)), bytes=len(encode(est)), chunks=1)
                    continue
                announce, chunks = estimate_chunks(est, seq=seq, chunk_size=spec["chunk"])
                server.add(chunks)
                node.publish_reliable(estimate_announce_key(M), announce)
                _say(t0=t0, pack_s=time.time() - t0, payload=len(encode(est)),
                     bytes=announce.size_bytes, chunks=announce.n_chunks)  # fmt: skip
            elif line.strip() == "report":
                _say(sent_bytes=server.sent_bytes, sent_chunks=server.sent_chunks)


def _agent(spec: dict[str, Any]) -> None:
    cfg = BusConfig(connect=[f"tcp/127.0.0.1:{spec['port']}"])
    with BusNode(cfg, mission=M, node_id="uav-1", role="agent") as node:
        receiver: EstimateReceiver | None = None

        def got(key: str, msg: Message) -> None:
            assert isinstance(msg, FloodEstimate)
            snap = receiver.snapshot() if receiver is not None else {}
            _say(t=time.time(), version=msg.version, shape=list(msg.depth.shape),
                 jacobian=list(msg.local_jacobian.shape) if msg.local_jacobian is not None
                 else None, receiver=snap)  # fmt: skip

        if spec["mode"] == "sample":
            node.subscribe(estimate_key(M), got)
        else:
            receiver = EstimateReceiver(node, got)
            receiver.subscribe()
        if not node.links.wait_alive("ground", timeout=60):
            raise SystemExit("the ground station never appeared")
        _say(ready=True)
        sys.stdin.read()  # stay up until the parent is done


# ----------------------------------------------------------------------------- the parent


class Child:
    def __init__(self, role: str, spec: dict[str, Any]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--child", role, json.dumps(spec)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
            start_new_session=True,
        )  # fmt: skip
        self.lines: queue.Queue[dict[str, Any]] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(json.loads(line))

    def line(self, timeout: float) -> dict[str, Any] | None:
        try:
            return self.lines.get(timeout=timeout)
        except queue.Empty:
            return None

    def send(self, text: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, 9)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_once(args: argparse.Namespace, mode: str, seed: int, cut: bool = False) -> dict[str, Any]:
    port = _free_port()
    ground = Child("ground", {"port": port, "mode": mode, "cache": str(args.cache),
                              "chunk": args.chunk_kib * 1024})  # fmt: skip
    children = [ground]
    try:
        if ground.line(120) is None:
            raise RuntimeError("the ground child did not start")
        with LinkEmulator(("127.0.0.1", port), rate_bps=args.rate_mbit * 1e6,
                          delay_s=args.delay_ms / 1000, loss=args.loss_pct / 100,
                          burst=args.burst, seed=seed) as link:  # fmt: skip
            agent = Child("agent", {"port": link.port, "mode": mode})
            children.append(agent)
            if agent.line(120) is None:
                raise RuntimeError("the agent child did not start")
            ground.send("publish")
            pub = ground.line(120)
            assert pub is not None
            if cut:
                time.sleep(max(0.0, pub["t0"] + args.cut_at - time.time()))
                link.cut()
                time.sleep(args.cut_s)
                link.restore()
            got = agent.line(max(1.0, pub["t0"] + args.wait - time.time()))
            ground.send("report")
            sent = ground.line(10) or {}
            stats = link.stats()
    finally:
        for c in reversed(children):
            c.close()
    row: dict[str, Any] = {"mode": mode, "cut": cut, "seed": seed, **pub, **sent,
                           "segments_lost": stats["segments_lost"],
                           "segments_sent": stats["segments_sent"]}  # fmt: skip
    row["seconds"] = None if got is None else got["t"] - pub["t0"]
    if got is not None:
        row.update(shape=got["shape"], jacobian=got["jacobian"], receiver=got["receiver"])
    if mode == "chunks" and "sent_bytes" in row:
        row["resent_bytes"] = row["sent_bytes"] - row["bytes"]
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="chunked runs (median)")
    p.add_argument("--anchor-runs", type=int, default=1, help="one-sample runs")
    p.add_argument("--wait", type=float, default=180.0, help="s an estimate is given to arrive")
    p.add_argument("--rate-mbit", type=float, default=10.0)
    p.add_argument("--delay-ms", type=float, default=20.0)
    p.add_argument("--loss-pct", type=float, default=10.0)
    p.add_argument("--burst", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--chunk-kib", type=int, default=ESTIMATE_CHUNK_BYTES // 1024)
    p.add_argument("--cut-at", type=float, default=1.5, help="s after the publish")
    p.add_argument("--cut-s", type=float, default=3.0, help="how long the link stays cut")
    p.add_argument("--no-cut", action="store_true", help="skip the cut run")
    p.add_argument("--cache", type=Path, default=CACHE, help="the estimate's arrays (npz)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        {"ground": _ground, "agent": _agent}[args.child[0]](json.loads(args.child[1]))
        return 0
    codec = _codec_times(build_fields(args.cache))  # the estimate, once, before any child
    load0 = os.getloadavg()
    rows = [run_once(args, "chunks", args.seed + i) for i in range(args.runs)]
    rows += [run_once(args, "sample", args.seed + 100 + i) for i in range(args.anchor_runs)]
    if not args.no_cut:
        rows.append(run_once(args, "chunks", args.seed + 200, cut=True))
    out = {**_summary(args, rows, load0), **codec}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        _print(args, out)
    return 0


def _codec_times(fields: dict[str, Any]) -> dict[str, Any]:
    """Seconds to pack and unpack the estimate (median of 3), and its sizes."""
    est = make_estimate(fields, 1)
    pack, unpack = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        blob, n = pack_estimate(est)
        t1 = time.perf_counter()
        unpack_estimate(blob, unpacked_bytes=n)
        pack.append(t1 - t0)
        unpack.append(time.perf_counter() - t1)
    return {"pack_s": float(np.median(pack)), "unpack_s": float(np.median(unpack)),
            "sample_bytes": len(encode(est)), "packed_bytes": len(blob)}  # fmt: skip


def _median(rows: list[dict[str, Any]]) -> float | None:
    t = [r["seconds"] for r in rows]
    return float(np.median(t)) if t and None not in t else None


def _summary(args: argparse.Namespace, rows: list[dict[str, Any]], load0: Any) -> dict[str, Any]:
    chunked = [r for r in rows if r["mode"] == "chunks" and not r["cut"]]
    sample = [r for r in rows if r["mode"] == "sample"]
    med_c, med_s = _median(chunked), _median(sample)
    return {
        "rows": rows, "load": [load0, os.getloadavg()], "chunked_median_s": med_c,
        "sample_median_s": med_s,
        "ratio": None if med_c is None or med_s is None else med_s / med_c,
        "target": "chunked <= 10 s", "target_met": med_c is not None and med_c <= 10.0,
    }  # fmt: skip


def _print(args: argparse.Namespace, out: dict[str, Any]) -> None:
    load0 = out["load"][0]
    print(
        f"200 x 200 Big Tujunga estimate over {args.rate_mbit:g} Mbit/s + {args.delay_ms:g} ms"
        f" + {args.loss_pct:g} % loss (burst {args.burst:g}); load {load0[0]:.2f} -> "
        f"{out['load'][1][0]:.2f}"
    )
    print("mode     cut  payload B   sent B  chunks  seconds  re-sent B  segments lost/sent")
    for r in out["rows"]:
        secs = "  never" if r["seconds"] is None else f"{r['seconds']:7.2f}"
        print(
            f"{r['mode']:7s}  {'yes' if r['cut'] else 'no ':3s}  {r['payload']:9d}  "
            f"{r['bytes']:8d}  {r['chunks']:6d}  {secs}  {r.get('resent_bytes', 0):9d}"
            f"  {r['segments_lost']}/{r['segments_sent']}"
        )
    med_c, med_s = out["chunked_median_s"], out["sample_median_s"]
    print(f"chunked median: {med_c if med_c is None else round(med_c, 2)} s; one sample: "
          f"{'not within the wait' if med_s is None else f'{med_s:.2f} s'}")  # fmt: skip
    if out["ratio"] is not None:
        print(f"one sample / chunked: {out['ratio']:.1f}x")
    elif med_c is not None and out["sample_median_s"] is None and args.anchor_runs:
        print(f"one sample / chunked: > {args.wait / med_c:.1f}x (the sample never came)")
    print(f"target (chunked <= 10 s) met: {out['target_met']}")
    print(f"packing {out['sample_bytes']} -> {out['packed_bytes']} bytes: pack "
          f"{out['pack_s']:.3f} s, unpack {out['unpack_s']:.3f} s (median of 3)")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
