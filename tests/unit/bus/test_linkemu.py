"""The link emulator's losses: the Gilbert model's statistics, and a lossy TCP relay that
still delivers every byte once and in order, late by the retransmission timeouts."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest

from swarm.bus.linkemu import GilbertLoss, LinkEmulator, retransmission_delay


def _runs(g: GilbertLoss, n: int) -> list[int]:
    return [g.attempts() for _ in range(n)]


@pytest.mark.parametrize(("loss", "burst"), [(0.01, 1.0), (0.10, 1.0), (0.20, 1.0), (0.10, 4.0)])
def test_the_share_lost_and_the_bursts_are_as_asked(loss: float, burst: float) -> None:
    g = GilbertLoss(loss, burst, seed=7)
    ks = _runs(g, 100_000)
    assert g.sent == sum(ks) and g.lost == sum(k - 1 for k in ks)
    assert g.lost / g.sent == pytest.approx(loss, rel=0.06)
    # a lost segment is sent again until the chain leaves the bad state: the run of losses
    # behind it is one burst, geometric with mean `burst`
    lost_runs = [k - 1 for k in ks if k > 1]
    assert sum(lost_runs) / len(lost_runs) == pytest.approx(burst, rel=0.06)


def test_no_loss_is_one_transmission_each() -> None:
    g = GilbertLoss(0.0)
    assert _runs(g, 1000) == [1] * 1000 and g.lost == 0


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"loss": 1.0}, "loss"), ({"loss": -0.1}, "loss"), ({"loss": 0.1, "burst": 0.5}, "burst"),
     ({"loss": 0.6, "burst": 1.0}, "at most 0.5")],
)  # fmt: skip
def test_bad_loss_settings_are_refused(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GilbertLoss(**kw)


def test_retransmission_timeouts_double() -> None:
    assert [retransmission_delay(k, 0.2) for k in (1, 2, 3, 4)] == pytest.approx(
        [0.0, 0.2, 0.6, 1.4]
    )


class _Sink:
    """A TCP server that reads one connection to its end."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.port = self.sock.getsockname()[1]
        self.data = bytearray()
        self.done = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            while chunk := conn.recv(65536):
                self.data += chunk
        self.done.set()


@pytest.mark.parametrize("loss", [0.0, 0.10])
def test_a_lossy_link_delivers_every_byte_in_order_late_by_its_timeouts(loss: float) -> None:
    sink = _Sink()
    payload = bytes(range(256)) * 1200  # 300 KiB: about 210 segments
    with LinkEmulator(("127.0.0.1", sink.port), loss=loss, rto_s=0.05, seed=3) as link:
        t0 = time.monotonic()
        with socket.create_connection(("127.0.0.1", link.port)) as c:
            c.sendall(payload)
        assert sink.done.wait(20.0)
        took = time.monotonic() - t0
        stats = link.stats()
    assert bytes(sink.data) == payload  # once, whole, in order
    if loss:
        assert stats["segments_lost"] > 0 and stats["segments_sent"] > 200
        assert took >= 0.05  # at least one retransmission timeout
    else:
        assert stats["segments_lost"] == 0


@pytest.mark.parametrize(
    ("flags", "why"),
    [(["--upstream", "127.0.0.1:9", "--rate-mbit", "-1"], "'-1': must be > 0"),
     (["--upstream", "127.0.0.1:9", "--loss-pct", "100"], "loss: 1.0 is not in [0, 1)"),
     ([], "the following arguments are required: --upstream")],
)  # fmt: skip
def test_the_command_line_refuses_bad_flags_in_one_line(flags: list[str], why: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "swarm.bus.linkemu", *flags],
                          capture_output=True, text=True, timeout=30)  # fmt: skip
    assert proc.returncode == 2 and why in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
