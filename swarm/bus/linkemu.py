"""A userspace link emulator: a TCP proxy with a rate limit, a delay, losses and a cut switch.

This kernel has no ``netem``, so the bus benchmarks shape their "radio" in
userspace. :class:`LinkEmulator` listens on a loopback port and relays every
connection to an upstream port. Both directions go through

* a **token bucket** of ``rate_bps`` bits per second and ``burst_bytes``
  bytes (one bucket per direction, shared by every connection, as on one
  radio link; each direction has its own, i.e. the link is full duplex);
* a **fixed one-way delay** of ``delay_s``;
* a **bounded queue** of ``buffer_bytes``: when it is full the proxy stops
  reading, so the sender's TCP stack sees back-pressure as from a slow link,
  instead of the proxy buffering a whole file.

The byte stream is cut into segments of ``segment_bytes`` (about one
Ethernet payload) that leave the bucket one by one and arrive ``delay_s``
later, so the delivery is smooth rather than in 64 KiB lumps.

**Losses** (``loss``, ``burst``): the proxy ends TCP on both sides, so a lost
packet cannot simply vanish; what a lossy radio does to a TCP stream is what is
emulated instead. Each segment's transmissions are drawn from a Gilbert model
(:class:`GilbertLoss`: a good and a bad state, loss rate ``loss``, mean burst
``burst`` segments); a segment lost ``k`` times arrives after ``k`` retransmission
timeouts more, doubling as TCP's do (``rto_s``, then ``2 rto_s``, ...), and spends
the link's tokens for each transmission. The stream stays in order, so a late
segment holds back the ones behind it (head-of-line blocking), as TCP's in-order
delivery does. Not modelled: fast retransmit (three duplicate ACKs recover an
isolated loss in a bulk transfer within about one round trip, sooner than the
timeout assumed here) and the sender's congestion window halving.

:meth:`LinkEmulator.cut` makes the link swallow bytes like a firewall drop
rule: what is queued is lost, whatever arrives is read and thrown away
(nothing is reset or closed, and a side that closes its socket is not told
to the other side), and new connections are closed at once. Zenoh notices
only when its lease runs out. :meth:`LinkEmulator.restore` lets bytes
through again (connections one side closed meanwhile are closed).

Differences from a real drop rule: the proxy still acknowledges the bytes it
swallows at the TCP level, so a sender's socket buffer never fills during a
cut; and a new connection is closed rather than left without an answer.

Usage as a library::

    with LinkEmulator(("127.0.0.1", 7450), rate_bps=10e6, delay_s=0.020) as link:
        connect_to = f"tcp/127.0.0.1:{link.port}"
        ...
        link.cut()
        link.restore()

The datagram mode, for ``udp/`` and ``quic/`` links (real losses, reordering), is
:mod:`swarm.bus.linkemu_udp`.

From the command line (SIGUSR1 cuts or restores the link; Ctrl-C stops)::

    python -m swarm.bus.linkemu --upstream 127.0.0.1:7450 --listen 127.0.0.1:7451 \
        --rate-mbit 10 --delay-ms 20
"""

from __future__ import annotations

import argparse
import math
import random
import signal
import socket
import sys
import threading
import time
from collections import deque
from types import FrameType
from typing import Protocol

__all__ = ["GilbertLoss", "LinkEmulator", "TokenBucket", "add_link_arguments", "run_until_stopped"]

#: Bytes read from a socket at once.
_READ = 65536


class TokenBucket:
    """A token bucket in virtual time: when may a segment of ``n`` bytes leave?

    Parameters
    ----------
    rate_bps : float
        Token rate, bits per second (> 0).
    burst_bytes : int
        Bucket depth, bytes: how much may leave at once after an idle spell.
    """

    def __init__(self, rate_bps: float, burst_bytes: int) -> None:
        if not math.isfinite(rate_bps) or rate_bps <= 0:
            raise ValueError(f"rate_bps: {rate_bps} is not > 0")
        if burst_bytes < 1:
            raise ValueError(f"burst_bytes: {burst_bytes} < 1")
        self.rate_Bps = rate_bps / 8.0
        self.burst_bytes = burst_bytes
        self._lock = threading.Lock()
        self._v = -math.inf  # the time at which the bucket is exactly empty

    def departure(self, n: int, now: float) -> float:
        """Reserve tokens for ``n`` bytes arriving at ``now`` (s); the time they may leave."""
        with self._lock:
            # a full bucket holds burst_bytes: the empty time lags now by at most that
            self._v = max(self._v, now - self.burst_bytes / self.rate_Bps)
            self._v += n / self.rate_Bps
            return max(now, self._v)

    def backlog_bytes(self, now: float) -> float:
        """Bytes reserved that have not left by ``now`` (the queue in front of the bucket)."""
        with self._lock:
            return max(0.0, self._v - now) * self.rate_Bps


class GilbertLoss:
    """Losses in bursts (the Gilbert model): how often must the next segment be sent?

    Two states, good (nothing is lost) and bad (everything is); each transmission first
    moves the chain (good to bad with ``p``, bad to good with ``1 / burst``), then is lost
    when the state is bad. The long-run share of lost transmissions is ``loss`` and a
    run of losses lasts ``burst`` transmissions on average (geometric).

    Parameters
    ----------
    loss : float
        Share of transmissions lost, in [0, 1); with ``burst`` = b at most b / (b + 1)
        (the good state must hold at least one transmission).
    burst : float
        Mean length of a run of losses, transmissions (>= 1; 1: independent losses).
    seed : int, optional
        Seed of the draws (None: from the OS).
    """

    def __init__(self, loss: float, burst: float = 1.0, seed: int | None = None) -> None:
        if not (math.isfinite(loss) and 0.0 <= loss < 1.0):
            raise ValueError(f"loss: {loss} is not in [0, 1)")
        if not (math.isfinite(burst) and burst >= 1.0):
            raise ValueError(f"burst: {burst} is not >= 1")
        p_bg = 1.0 / burst
        p_gb = loss * p_bg / (1.0 - loss)
        if p_gb > 1.0:
            raise ValueError(f"loss {loss} with burst {burst}: at most {burst / (burst + 1):g}")
        self.loss, self.burst = loss, burst
        self._p_gb, self._p_bg = p_gb, p_bg
        self._bad = False
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self.sent = 0
        self.lost = 0

    def attempts(self) -> int:
        """Transmissions of the next segment until one gets through (1: none lost)."""
        with self._lock:
            k = 1
            while self._step():
                k += 1
            return k

    def lost_next(self) -> bool:
        """Whether the next transmission (a datagram, sent once) is lost."""
        with self._lock:
            return self._step()

    def _step(self) -> bool:
        self.sent += 1
        if self._p_gb == 0.0:
            return False
        u = self._rng.random()
        self._bad = u >= self._p_bg if self._bad else u < self._p_gb
        self.lost += self._bad
        return self._bad


def retransmission_delay(attempts: int, rto_s: float) -> float:
    """Extra delay of a segment sent ``attempts`` times: ``rto_s (2**(attempts - 1) - 1)``,
    the retransmission timeouts doubling after each loss, as TCP's do."""
    return rto_s * float(2 ** (attempts - 1) - 1)


class _Pipe:
    """One direction of one relayed connection: reader and writer threads."""

    def __init__(
        self,
        emu: LinkEmulator,
        conn: _Connection,
        src: socket.socket,
        dst: socket.socket,
        bucket: TokenBucket | None,
        losses: GilbertLoss | None,
        name: str,
    ) -> None:
        self._emu = emu
        self._losses = losses
        self._conn = conn
        self._src = src
        self._dst = dst
        self._bucket = bucket
        self._cond = threading.Condition()
        self._queue: deque[tuple[float, bytes]] = deque()
        self._queued = 0
        self._last_due = -math.inf
        self._eof = False
        self.forwarded = 0
        self.dropped = 0
        self._reader = threading.Thread(target=self._read, name=f"{name}-rx", daemon=True)
        self._writer = threading.Thread(target=self._write, name=f"{name}-tx", daemon=True)

    def start(self) -> None:
        self._reader.start()
        self._writer.start()

    def drop_queued(self) -> None:
        """Lose what is in flight (the link was cut)."""
        with self._cond:
            self.dropped += self._queued
            self._queue.clear()
            self._queued = 0
            self._cond.notify_all()

    def _read(self) -> None:
        emu = self._emu
        seg = emu.segment_bytes
        try:
            while data := self._src.recv(_READ):
                with self._cond:
                    while self._queued >= emu.buffer_bytes and not emu.is_cut and not self._eof:
                        self._cond.wait(0.1)
                    if emu.is_cut or self._eof:
                        self.dropped += len(data)
                        continue
                    now = time.monotonic()
                    for i in range(0, len(data), seg):
                        piece = data[i : i + seg]
                        k = 1 if self._losses is None else self._losses.attempts()
                        leave = (
                            now
                            if self._bucket is None
                            else self._bucket.departure(k * len(piece), now)
                        )
                        late = retransmission_delay(k, emu.rto_s)
                        # in order: a late segment holds back the ones behind it
                        due = max(leave + emu.delay_s + late, self._last_due)
                        self._last_due = due
                        self._queue.append((due, piece))
                        self._queued += len(piece)
                    self._cond.notify_all()
        except OSError:
            pass
        self._conn.side_closed(self._src)
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    def _write(self) -> None:
        while True:
            with self._cond:
                while not self._queue:
                    if self._eof:
                        self._conn.flushed(self._dst)
                        return
                    self._cond.wait()
                now = time.monotonic()
                due = self._queue[0][0]
                if due > now:
                    self._cond.wait(due - now)
                    continue
                batch: list[bytes] = []
                while self._queue and self._queue[0][0] <= now:
                    batch.append(self._queue.popleft()[1])
                n = sum(map(len, batch))
                self._queued -= n
                self._cond.notify_all()
            if self._emu.is_cut:
                self.dropped += n
                continue
            try:
                self._dst.sendall(b"".join(batch))
            except OSError:
                self._conn.close()
                return
            self.forwarded += n


class _Connection:
    """A relayed connection: two sockets, two pipes."""

    def __init__(self, emu: LinkEmulator, down: socket.socket, up: socket.socket, n: int) -> None:
        self._emu = emu
        self._lock = threading.Lock()
        self.down, self.up = down, up
        self._gone: set[socket.socket] = set()
        self.pipes = (
            _Pipe(emu, self, down, up, emu.buckets[0], emu.losses[0], f"link{n}-up"),
            _Pipe(emu, self, up, down, emu.buckets[1], emu.losses[1], f"link{n}-down"),
        )

    def start(self) -> None:
        for p in self.pipes:
            p.start()

    def side_closed(self, sock: socket.socket) -> None:
        """``sock``'s peer closed (or failed): tell the other side, unless the link is cut."""
        with self._lock:
            self._gone.add(sock)
            both = len(self._gone) == 2
        if both:
            self.close()
        elif not self._emu.is_cut:
            self._emu.forget_later(self)  # the writer of the other pipe flushes, then shuts

    def flushed(self, dst: socket.socket) -> None:
        """The pipe towards ``dst`` ended (its source closed) and sent everything."""
        if self._emu.is_cut:
            return  # a drop rule passes no FIN: ``dst`` learns from its lease
        try:
            dst.shutdown(socket.SHUT_WR)
        except OSError:
            pass

    @property
    def half_dead(self) -> bool:
        with self._lock:
            return bool(self._gone)

    def close(self) -> None:
        for sock in (self.down, self.up):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        self._emu.forget(self)


class LinkEmulator:
    """A TCP proxy on loopback that emulates a slow, late or cut link.

    Parameters
    ----------
    upstream : (host, port)
        Where every accepted connection is relayed to.
    rate_bps : float, optional
        Rate limit of each direction, bits per second (None: unlimited).
    delay_s : float
        Fixed one-way delay of each direction, s.
    burst_bytes : int, optional
        Token-bucket depth, bytes (default: two segments).
    buffer_bytes : int, optional
        Bytes queued per direction and connection before the proxy stops
        reading (default: the bandwidth-delay product plus 64 KiB; 4 MiB
        without a rate limit).
    segment_bytes : int
        Size of the pieces the stream is shaped in, bytes.
    listen : (host, port)
        Where to listen; port 0 picks a free one (:attr:`port`).
    socket_buffer_bytes : int
        ``SO_RCVBUF`` and ``SO_SNDBUF`` of the proxy's sockets, so that the
        kernel does not hide megabytes of queue behind the emulated link.
    loss : float
        Share of segments lost per transmission, each direction (module docstring).
    burst : float
        Mean length of a burst of losses, segments (1: independent losses).
    rto_s : float, optional
        The first retransmission timeout, s (default: Linux's 200 ms minimum plus the
        round trip, ``0.2 + 2 delay_s``).
    seed : int, optional
        Seed of the losses (the two directions draw from ``seed`` and ``seed + 1``).
    """

    def __init__(
        self,
        upstream: tuple[str, int],
        *,
        rate_bps: float | None = None,
        delay_s: float = 0.0,
        burst_bytes: int | None = None,
        buffer_bytes: int | None = None,
        segment_bytes: int = 1448,
        listen: tuple[str, int] = ("127.0.0.1", 0),
        socket_buffer_bytes: int = 128 * 1024,
        loss: float = 0.0,
        burst: float = 1.0,
        rto_s: float | None = None,
        seed: int | None = None,
    ) -> None:
        if not math.isfinite(delay_s) or delay_s < 0:
            raise ValueError(f"delay_s: {delay_s} is not >= 0")
        if segment_bytes < 1:
            raise ValueError(f"segment_bytes: {segment_bytes} < 1")
        self.upstream = upstream
        self.rate_bps = rate_bps
        self.delay_s = delay_s
        self.segment_bytes = segment_bytes
        if burst_bytes is None:
            burst_bytes = 2 * segment_bytes
        if buffer_bytes is None:
            bdp = 0 if rate_bps is None else int(rate_bps / 8 * delay_s)
            buffer_bytes = bdp + 64 * 1024 if rate_bps is not None else 4 << 20
        if buffer_bytes < segment_bytes:
            raise ValueError(f"buffer_bytes: {buffer_bytes} < segment_bytes {segment_bytes}")
        self.buffer_bytes = buffer_bytes
        self.burst_bytes = burst_bytes
        self.socket_buffer_bytes = socket_buffer_bytes
        self.buckets: tuple[TokenBucket | None, TokenBucket | None] = (
            (TokenBucket(rate_bps, burst_bytes), TokenBucket(rate_bps, burst_bytes))
            if rate_bps is not None
            else (None, None)
        )
        self.loss, self.burst = loss, burst
        self.rto_s = 0.2 + 2.0 * delay_s if rto_s is None else rto_s
        if not (math.isfinite(self.rto_s) and self.rto_s > 0):
            raise ValueError(f"rto_s: {self.rto_s} is not > 0")
        self.losses: tuple[GilbertLoss | None, GilbertLoss | None] = (
            (GilbertLoss(loss, burst, seed), GilbertLoss(loss, burst, None if seed is None
                                                         else seed + 1))
            if loss > 0
            else (None, None)
        )  # fmt: skip
        self._cut = threading.Event()
        self._lock = threading.Lock()
        self._conns: list[_Connection] = []
        self._n = 0
        self._closed = False
        self.accepted = 0
        self.refused = 0
        self._done = [0, 0, 0]  # forwarded up, down and dropped by closed connections
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind(listen)
        self._listener.listen()
        self.port: int = self._listener.getsockname()[1]
        self._thread = threading.Thread(target=self._accept, name="linkemu-accept", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ control

    @property
    def is_cut(self) -> bool:
        """Whether the link swallows everything now."""
        return self._cut.is_set()

    def cut(self) -> None:
        """Swallow every byte from now on, and lose what is in flight (a drop rule)."""
        self._cut.set()
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            for pipe in conn.pipes:
                pipe.drop_queued()

    def restore(self) -> None:
        """Let bytes through again; connections one side closed during the cut are closed."""
        self._cut.clear()
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            if conn.half_dead:
                conn.close()

    def stats(self) -> dict[str, int]:
        """Connections and bytes: accepted, refused (while cut), forwarded, dropped; and
        the segments' transmissions and losses (0 without ``loss``)."""
        with self._lock:
            conns = list(self._conns)
        sent = sum(g.sent for g in self.losses if g is not None)
        lost = sum(g.lost for g in self.losses if g is not None)
        return {
            "segments_sent": sent,
            "segments_lost": lost,
            "accepted": self.accepted,
            "refused": self.refused,
            "open": len(conns),
            "forwarded_up": self._done[0] + sum(c.pipes[0].forwarded for c in conns),
            "forwarded_down": self._done[1] + sum(c.pipes[1].forwarded for c in conns),
            "dropped": self._done[2] + sum(p.dropped for c in conns for p in c.pipes),
        }

    # ------------------------------------------------------------------ internals

    def _tune(self, sock: socket.socket) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            sock.setsockopt(socket.SOL_SOCKET, opt, self.socket_buffer_bytes)

    def _accept(self) -> None:
        while True:
            try:
                down, _ = self._listener.accept()
            except OSError:
                return
            if self._cut.is_set() or self._closed:
                self.refused += 1
                down.close()
                continue
            try:
                self._tune(down)
                up = socket.create_connection(self.upstream, timeout=5.0)
                up.settimeout(None)
                self._tune(up)
            except OSError:  # the far end is down
                down.close()
                continue
            with self._lock:
                self._n += 1
                conn = _Connection(self, down, up, self._n)
                self._conns.append(conn)
                self.accepted += 1
            conn.start()

    def forget_later(self, conn: _Connection) -> None:
        """A side closed while the link is up: close the rest once the other pipe flushed."""
        timer = threading.Timer(self.delay_s + 1.0, conn.close)
        timer.daemon = True
        timer.start()

    def forget(self, conn: _Connection) -> None:
        with self._lock:
            if conn in self._conns:
                self._conns.remove(conn)
                up, down = conn.pipes
                self._done[0] += up.forwarded
                self._done[1] += down.forwarded
                self._done[2] += up.dropped + down.dropped

    def close(self) -> None:
        """Stop listening and close every relayed connection."""
        self._closed = True
        self._listener.close()
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            conn.close()

    def __enter__(self) -> LinkEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        rate = "unlimited" if self.rate_bps is None else f"{self.rate_bps / 1e6:g} Mbit/s"
        state = "cut" if self.is_cut else "up"
        lossy = f", {100 * self.loss:g} % loss (bursts of {self.burst:g})" if self.loss else ""
        return (
            f"LinkEmulator(127.0.0.1:{self.port} -> {self.upstream[0]}:{self.upstream[1]}, "
            f"{rate}, {1000 * self.delay_s:g} ms{lossy}, {state})"
        )


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT")
    return host or "127.0.0.1", int(port)


def add_link_arguments(parser: argparse.ArgumentParser, *, unit: str = "segments") -> None:
    """The flags both modes share: ``--upstream``, ``--listen``, ``--rate-mbit``,
    ``--delay-ms``, ``--buffer-kib``, ``--loss-pct``, ``--burst``, ``--seed``."""
    parser.add_argument("--upstream", type=_host_port, required=True, help="HOST:PORT to relay to")
    parser.add_argument(
        "--listen", type=_host_port, default=("127.0.0.1", 0), help="HOST:PORT (default: free port)"
    )
    parser.add_argument("--rate-mbit", type=_positive, help="rate limit per direction, Mbit/s")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay, ms")
    parser.add_argument("--buffer-kib", type=int, help="queue per direction, KiB")
    parser.add_argument("--loss-pct", type=float, default=0.0, help=f"{unit} lost, %%")
    parser.add_argument("--burst", type=float, default=1.0, help=f"mean loss burst, {unit}")
    parser.add_argument("--seed", type=int, default=None, help="seed of the losses")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be > 0")
    return value


class _Link(Protocol):
    @property
    def is_cut(self) -> bool: ...
    def cut(self) -> None: ...
    def restore(self) -> None: ...
    def close(self) -> None: ...
    def stats(self) -> dict[str, int]: ...


def run_until_stopped(emu: _Link) -> int:
    """Run an emulated link until Ctrl-C; SIGUSR1 cuts or restores it. Exit status 0."""

    def toggle(signum: int, frame: FrameType | None) -> None:
        if emu.is_cut:
            emu.restore()
        else:
            emu.cut()
        print(f"linkemu: {emu!r}", file=sys.stderr, flush=True)

    signal.signal(signal.SIGUSR1, toggle)
    print(f"linkemu: {emu!r} (SIGUSR1: cut/restore, Ctrl-C: stop)", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
        print(f"linkemu: {emu.stats()}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run one emulated TCP link until Ctrl-C; SIGUSR1 cuts or restores it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_link_arguments(parser)
    args = parser.parse_args(argv)
    try:
        emu = LinkEmulator(
            args.upstream,
            rate_bps=None if args.rate_mbit is None else args.rate_mbit * 1e6,
            delay_s=args.delay_ms / 1000.0,
            buffer_bytes=None if args.buffer_kib is None else args.buffer_kib * 1024,
            listen=args.listen,
            loss=args.loss_pct / 100.0,
            burst=args.burst,
            seed=args.seed,
        )
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    return run_until_stopped(emu)


if __name__ == "__main__":
    raise SystemExit(main())
