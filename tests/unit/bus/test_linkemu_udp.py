"""The datagram link emulator: per-datagram losses in bursts, reordering, rate and delay,
both directions, nothing duplicated; and its command line."""

from __future__ import annotations

import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from swarm.bus.linkemu import GilbertLoss
from swarm.bus.linkemu_udp import DatagramEmulator


class _Sink:
    """A UDP server that records each datagram's number (its first 4 bytes) and time, and
    echoes the datagrams that start with the number 0xFFFFFFFF."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # no kernel drops
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.got: list[tuple[int, float]] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:
                return
            (n,) = struct.unpack_from("!I", data)
            if n == 0xFFFFFFFF:
                self.sock.sendto(data, addr)
            else:
                self.got.append((n, time.monotonic()))

    def wait_quiet(self, quiet: float = 0.3, timeout: float = 10.0) -> None:
        """Until nothing arrived for ``quiet`` s."""
        end, last = time.monotonic() + timeout, -1
        while time.monotonic() < end and len(self.got) != last:
            last = len(self.got)
            time.sleep(quiet)


@pytest.fixture
def sink() -> Iterator[_Sink]:
    s = _Sink()
    yield s
    s.sock.close()


def _send(port: int, n: int, size: int = 64, pace_s: float = 0.0) -> socket.socket:
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.connect(("127.0.0.1", port))
    pad = b"x" * (size - 4)
    for i in range(n):
        c.send(struct.pack("!I", i) + pad)
        if pace_s:
            time.sleep(pace_s)
    return c


def _runs(lost: list[bool]) -> list[int]:
    runs, k = [], 0
    for x in lost:
        if x:
            k += 1
        elif k:
            runs.append(k)
            k = 0
    return runs


@pytest.mark.parametrize(("loss", "burst"), [(0.05, 1.0), (0.10, 3.0), (0.20, 1.0), (0.20, 3.0)])
def test_per_datagram_losses_have_the_share_and_the_bursts_asked(loss: float, burst: float) -> None:
    g = GilbertLoss(loss, burst, seed=11)
    lost = [g.lost_next() for _ in range(100_000)]
    assert g.sent == 100_000 and g.lost == sum(lost)
    assert g.lost / g.sent == pytest.approx(loss, rel=0.06)
    runs = _runs(lost)
    assert sum(runs) / len(runs) == pytest.approx(burst, rel=0.06)


def test_a_lossy_relay_loses_its_share_in_bursts_and_duplicates_nothing(sink: _Sink) -> None:
    with DatagramEmulator(("127.0.0.1", sink.port), loss=0.10, burst=3.0, seed=5) as link:
        c = _send(link.port, 3000, pace_s=0.0002)
        sink.wait_quiet()
        stats = link.stats()
        c.close()
    got = [n for n, _ in sink.got]
    assert len(got) == len(set(got))  # nothing duplicated
    assert set(got) <= set(range(3000))
    assert stats["received_up"] == 3000 and stats["lost"] + stats["forwarded_up"] == 3000
    assert len(got) == stats["forwarded_up"]
    assert stats["lost"] / 3000 == pytest.approx(0.10, abs=0.03)
    missing = [i not in set(got) for i in range(3000)]
    runs = _runs(missing)
    assert 2.0 <= sum(runs) / len(runs) <= 4.2  # bursts of 3 on average
    assert stats["reordered"] == 0 and got == sorted(got)  # no reordering asked: in order


def test_a_share_of_datagrams_is_held_back_and_overtaken(sink: _Sink) -> None:
    n = 1000
    with DatagramEmulator(("127.0.0.1", sink.port), reorder=0.10, reorder_delay_s=0.05,
                          seed=2) as link:  # fmt: skip
        c = _send(link.port, n, pace_s=0.0005)
        sink.wait_quiet()
        stats = link.stats()
        c.close()
    got = [k for k, _ in sink.got]
    assert sorted(got) == list(range(n))  # every one once: reordered, not lost
    assert stats["reordered"] / n == pytest.approx(0.10, abs=0.035)
    # a datagram is out of place when one sent after it arrived first
    seen, late = -1, 0
    for k in got:
        if k < seen:
            late += 1
        seen = max(seen, k)
    assert late >= 0.8 * stats["reordered"] and late <= stats["reordered"]


def test_rate_and_delay_are_applied_and_a_full_queue_drops(sink: _Sink) -> None:
    # 40 datagrams of 1250 bytes at 1 Mbit/s: 10 ms each, 0.4 s in all, plus 30 ms
    with DatagramEmulator(("127.0.0.1", sink.port), rate_bps=1e6, delay_s=0.03) as link:
        t0 = time.monotonic()
        c = _send(link.port, 40, size=1250)
        sink.wait_quiet()
        c.close()
        assert link.stats()["overflow"] == 0
    times = [t for _, t in sink.got]
    assert len(times) == 40
    assert times[0] - t0 >= 0.03 and times[-1] - t0 >= 0.37
    # a queue of 5 datagrams: a burst of 40 loses most of them, counted
    with DatagramEmulator(("127.0.0.1", sink.port), rate_bps=1e6, buffer_bytes=5 * 1250) as link:
        c = _send(link.port, 40, size=1250)
        time.sleep(0.3)
        c.close()
        stats = link.stats()
    assert stats["overflow"] >= 30 and stats["overflow"] + stats["forwarded_up"] == 40


def test_replies_go_back_to_their_client_and_a_cut_drops_both_ways(sink: _Sink) -> None:
    ping = struct.pack("!I", 0xFFFFFFFF) + b"ping"
    with DatagramEmulator(("127.0.0.1", sink.port), delay_s=0.01) as link:
        clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        for c in clients:
            c.settimeout(2.0)
            c.connect(("127.0.0.1", link.port))
            c.send(ping)
            assert c.recv(100) == ping  # the echo came back to this client
        assert link.stats()["flows"] == 2
        link.cut()
        clients[0].send(ping)
        clients[0].settimeout(0.3)
        with pytest.raises(TimeoutError):
            clients[0].recv(100)
        assert link.stats()["dropped"] >= 1 and "cut" in repr(link)
        link.restore()
        clients[0].settimeout(2.0)
        clients[0].send(ping)
        assert clients[0].recv(100) == ping
        for c in clients:
            c.close()


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"reorder": 1.0}, "reorder"), ({"reorder_delay_s": 0.0}, "reorder_delay_s"),
     ({"delay_s": -1.0}, "delay_s"), ({"loss": 0.6}, "at most 0.5"),
     ({"buffer_bytes": 100}, "buffer_bytes")],
)  # fmt: skip
def test_bad_settings_are_refused(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        DatagramEmulator(("127.0.0.1", 9), **kw)  # type: ignore[arg-type]


def test_the_command_line_refuses_bad_flags_in_one_line() -> None:
    for flags, why in (
        (["--upstream", "127.0.0.1:9", "--reorder-pct", "100"], "reorder: 1.0 is not in [0, 1)"),
        (["--upstream", "127.0.0.1:9", "--rate-mbit", "0"], "'0': must be > 0"),
        (["--upstream", "nowhere"], "'nowhere': expected HOST:PORT"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "swarm.bus.linkemu_udp", *flags],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert proc.returncode == 2 and why in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


def test_the_command_line_relays_until_ctrl_c(sink: _Sink) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm.bus.linkemu_udp", "--upstream", f"127.0.0.1:{sink.port}",
         "--listen", f"127.0.0.1:{port}", "--delay-ms", "5", "--loss-pct", "10", "--burst", "3",
         "--reorder-pct", "5", "--seed", "1"],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
        assert "10 % loss (bursts of 3), 5 % held back 5 ms, up" in first, first
        _send(port, 200, pace_s=0.001).close()
        sink.wait_quiet()
    finally:
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=10)[1]
    assert proc.returncode == 0 and "'received_up': 200" in rest, rest
    assert 100 < len(sink.got) < 200
