"""The link emulator's datagram mode: a UDP relay with a rate limit, a delay, losses in
bursts, reordering and a cut switch, for ``udp/`` and ``quic/`` Zenoh links.

The TCP mode (:mod:`swarm.bus.linkemu`) ends TCP on both sides, so it can only *model*
what losses do to a stream. Datagrams can really be lost: :class:`DatagramEmulator`
listens on a UDP port and relays every datagram, each way, to and from an upstream
UDP port, and a lost datagram is simply not sent on; the protocol above it (QUIC's loss
recovery, Zenoh's) sees a real loss and does what it does. Each client address (the
source of the first datagram) gets its own upstream socket, so the upstream sees one
peer per client, as through a NAT. Each direction, every datagram goes through

* a **token bucket** of ``rate_bps`` (:class:`~swarm.bus.linkemu.TokenBucket`; one per
  direction, shared by the clients, as on one radio) and a **queue** of
  ``buffer_bytes``: a datagram that finds the queue full is dropped (``overflow``), as
  a radio's queue tail-drops;
* **losses**: a Gilbert chain (:class:`~swarm.bus.linkemu.GilbertLoss`), one draw per
  datagram, loss rate ``loss`` and mean burst ``burst`` datagrams; a lost datagram has
  spent its air time (its tokens);
* a **fixed one-way delay** ``delay_s``, and **reordering**: a share ``reorder`` of the
  datagrams is held back ``reorder_delay_s`` more, so the ones sent just after it
  overtake it (as a radio's retries or two paths do).

Nothing is duplicated. :meth:`DatagramEmulator.cut` drops everything in flight and
everything that arrives until :meth:`~DatagramEmulator.restore`. Client flows are never
expired (a benchmark's few); an upstream that is down makes sends fail, counted in
``send_errors``.

Usage::

    with DatagramEmulator(("127.0.0.1", 7450), rate_bps=10e6, delay_s=0.020, loss=0.1,
                          burst=3, reorder=0.05) as link:
        connect_to = f"quic/127.0.0.1:{link.port}"

From the command line (the TCP mode's flags, plus ``--reorder-pct`` and ``--reorder-ms``;
SIGUSR1 cuts or restores, Ctrl-C stops)::

    python -m swarm.bus.linkemu_udp --upstream 127.0.0.1:7450 --rate-mbit 10 \
        --delay-ms 20 --loss-pct 10 --burst 3 --reorder-pct 5
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
import socket
import threading
import time

from swarm.bus.linkemu import GilbertLoss, TokenBucket, add_link_arguments, run_until_stopped

__all__ = ["DatagramEmulator"]

#: Largest datagram read, bytes.
_MAX_DATAGRAM = 65535
#: What the relay counts, per direction where it makes sense ("_up": client to upstream).
_COUNTERS = ("received_up", "received_down", "forwarded_up", "forwarded_down", "lost",
             "reordered", "overflow", "dropped", "send_errors")  # fmt: skip


class DatagramEmulator:
    """A UDP relay on loopback that emulates a slow, lossy, reordering or cut radio.

    Parameters
    ----------
    upstream : (host, port)
        Where every client's datagrams are relayed to.
    rate_bps : float, optional
        Rate limit of each direction, bits per second (None: unlimited).
    delay_s : float
        Fixed one-way delay of each direction, s.
    loss : float
        Share of datagrams lost, each direction, in [0, 1).
    burst : float
        Mean length of a run of lost datagrams (1: independent losses).
    reorder : float
        Share of datagrams held back ``reorder_delay_s`` more, in [0, 1).
    reorder_delay_s : float, optional
        Their extra delay, s (default: ``max(delay_s, 0.005)``).
    buffer_bytes : int, optional
        Queue of each direction before the bucket, bytes (default: the bandwidth-delay
        product plus 64 KiB; unbounded without a rate limit).
    burst_bytes : int, optional
        Token-bucket depth, bytes (default: 3000, two full datagrams of a 1500-byte MTU).
    listen : (host, port)
        Where to listen; port 0 picks a free one (:attr:`port`).
    seed : int, optional
        Seed of the draws (the directions' losses draw from ``seed`` and ``seed + 1``,
        their reordering from ``seed + 2`` and ``seed + 3``).

    Raises
    ------
    ValueError
        A setting out of range (named).
    OSError
        The listen address cannot be bound.
    """

    def __init__(
        self,
        upstream: tuple[str, int],
        *,
        rate_bps: float | None = None,
        delay_s: float = 0.0,
        loss: float = 0.0,
        burst: float = 1.0,
        reorder: float = 0.0,
        reorder_delay_s: float | None = None,
        buffer_bytes: int | None = None,
        burst_bytes: int = 3000,
        listen: tuple[str, int] = ("127.0.0.1", 0),
        seed: int | None = None,
    ) -> None:
        if not math.isfinite(delay_s) or delay_s < 0:
            raise ValueError(f"delay_s: {delay_s} is not >= 0")
        if not (math.isfinite(reorder) and 0.0 <= reorder < 1.0):
            raise ValueError(f"reorder: {reorder} is not in [0, 1)")
        self.reorder_delay_s = max(delay_s, 0.005) if reorder_delay_s is None else reorder_delay_s
        if not (math.isfinite(self.reorder_delay_s) and self.reorder_delay_s > 0):
            raise ValueError(f"reorder_delay_s: {self.reorder_delay_s} is not > 0")
        if buffer_bytes is None and rate_bps is not None:
            buffer_bytes = int(rate_bps / 8 * delay_s) + 64 * 1024
        if buffer_bytes is not None and buffer_bytes < 1500:
            raise ValueError(f"buffer_bytes: {buffer_bytes} < 1500")
        self.upstream, self.rate_bps, self.delay_s = upstream, rate_bps, delay_s
        self.loss, self.burst, self.reorder = loss, burst, reorder
        self.buffer_bytes = buffer_bytes
        s = (None,) * 4 if seed is None else tuple(seed + i for i in range(4))
        self._losses = (GilbertLoss(loss, burst, s[0]), GilbertLoss(loss, burst, s[1]))
        self._shuffle = (random.Random(s[2]), random.Random(s[3]))
        self._buckets = (
            (TokenBucket(rate_bps, burst_bytes), TokenBucket(rate_bps, burst_bytes))
            if rate_bps is not None
            else None
        )
        self._count = dict.fromkeys(_COUNTERS, 0)
        self._cond = threading.Condition()
        self._heap: list[tuple[float, int, socket.socket, tuple[str, int] | None, bytes]] = []
        self._order = itertools.count()
        self._flows: dict[tuple[str, int], socket.socket] = {}
        self._cut = threading.Event()
        self._closed = False
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(listen)
        self.port: int = self._sock.getsockname()[1]
        self._threads = [
            threading.Thread(target=self._read_clients, name="udpemu-rx", daemon=True),
            threading.Thread(target=self._write, name="udpemu-tx", daemon=True),
        ]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ control

    @property
    def is_cut(self) -> bool:
        """Whether the link drops everything now."""
        return self._cut.is_set()

    def cut(self) -> None:
        """Drop every datagram from now on, and those in flight (a drop rule)."""
        self._cut.set()
        with self._cond:
            self._count["dropped"] += len(self._heap)
            self._heap.clear()
            self._cond.notify_all()

    def restore(self) -> None:
        """Let datagrams through again."""
        self._cut.clear()

    def stats(self) -> dict[str, int]:
        """Datagrams received and forwarded each way; lost, held back (reordered), dropped
        by a full queue (overflow) or a cut; failed sends; client flows."""
        with self._cond:
            return {**self._count, "flows": len(self._flows)}

    def close(self) -> None:
        """Stop relaying and close every socket."""
        with self._cond:
            self._closed = True
            self._heap.clear()
            self._cond.notify_all()
            flows = list(self._flows.values())
        for sock in (self._sock, *flows):
            sock.close()

    def __enter__(self) -> DatagramEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        rate = "unlimited" if self.rate_bps is None else f"{self.rate_bps / 1e6:g} Mbit/s"
        lossy = f", {100 * self.loss:g} % loss (bursts of {self.burst:g})" if self.loss else ""
        shuffled = (
            f", {100 * self.reorder:g} % held back {1000 * self.reorder_delay_s:g} ms"
            if self.reorder
            else ""
        )
        return (
            f"DatagramEmulator(udp 127.0.0.1:{self.port} -> {self.upstream[0]}:"
            f"{self.upstream[1]}, {rate}, {1000 * self.delay_s:g} ms{lossy}{shuffled}, "
            f"{'cut' if self.is_cut else 'up'})"
        )

    # ------------------------------------------------------------------ internals

    def _read_clients(self) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
            except ConnectionRefusedError:
                continue  # an ICMP error of an earlier send to a client that went away
            except OSError:
                return  # closed
            up = self._flow(addr)
            if up is not None:
                self._relay(0, data, up, None)

    def _flow(self, addr: tuple[str, int]) -> socket.socket | None:
        """The upstream socket of a client (made on its first datagram)."""
        with self._cond:
            if self._closed:
                return None
            up = self._flows.get(addr)
            if up is None:
                up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                up.bind((self._sock.getsockname()[0], 0))
                up.connect(self.upstream)
                self._flows[addr] = up
                t = threading.Thread(target=self._read_upstream, args=(up, addr), daemon=True)
                t.start()
            return up

    def _read_upstream(self, up: socket.socket, addr: tuple[str, int]) -> None:
        while True:
            try:
                data = up.recv(_MAX_DATAGRAM)
            except ConnectionRefusedError:
                continue  # the upstream is not listening (yet): what we sent was lost
            except OSError:
                return
            self._relay(1, data, self._sock, addr)

    def _relay(self, way: int, data: bytes, out: socket.socket, to: tuple[str, int] | None) -> None:
        """Queue one datagram of direction ``way`` (0: to the upstream), or drop it."""
        now = time.monotonic()
        with self._cond:
            self._count[("received_up", "received_down")[way]] += 1
            if self._cut.is_set() or self._closed:
                self._count["dropped"] += 1
                return
            leave = now
            if self._buckets is not None:
                bucket = self._buckets[way]
                queued = bucket.backlog_bytes(now)
                if self.buffer_bytes is not None and queued + len(data) > self.buffer_bytes:
                    self._count["overflow"] += 1
                    return
                leave = bucket.departure(len(data), now)
            if self._losses[way].lost_next():
                self._count["lost"] += 1
                return
            due = leave + self.delay_s
            if self.reorder and self._shuffle[way].random() < self.reorder:
                due += self.reorder_delay_s
                self._count["reordered"] += 1
            heapq.heappush(self._heap, (due, next(self._order), out, to, data))
            self._cond.notify_all()

    def _write(self) -> None:
        while True:
            with self._cond:
                while not self._heap and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                wait = self._heap[0][0] - time.monotonic()
                if wait > 0:
                    self._cond.wait(wait)
                    continue
                _, _, out, to, data = heapq.heappop(self._heap)
            try:
                if to is None:
                    out.send(data)
                else:
                    out.sendto(data, to)
            except OSError:
                with self._cond:
                    self._count["send_errors"] += 1
                continue
            with self._cond:
                self._count["forwarded_up" if to is None else "forwarded_down"] += 1


def main(argv: list[str] | None = None) -> int:
    """Run one emulated datagram link until Ctrl-C; SIGUSR1 cuts or restores it."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_link_arguments(parser, unit="datagrams")
    parser.add_argument("--reorder-pct", type=float, default=0.0, help="datagrams held back, %%")
    parser.add_argument("--reorder-ms", type=float, default=None,
                        help="their extra delay, ms (default: the delay, at least 5)")  # fmt: skip
    args = parser.parse_args(argv)
    try:
        emu = DatagramEmulator(
            args.upstream,
            rate_bps=None if args.rate_mbit is None else args.rate_mbit * 1e6,
            delay_s=args.delay_ms / 1000.0,
            loss=args.loss_pct / 100.0,
            burst=args.burst,
            reorder=args.reorder_pct / 100.0,
            reorder_delay_s=None if args.reorder_ms is None else args.reorder_ms / 1000.0,
            buffer_bytes=None if args.buffer_kib is None else args.buffer_kib * 1024,
            listen=args.listen,
            seed=args.seed,
        )
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    return run_until_stopped(emu)


if __name__ == "__main__":
    raise SystemExit(main())
