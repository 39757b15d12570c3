"""Every connection string in the docs is one the project accepts.

Zenoh endpoints (``tcp/127.0.0.1:7447``, ``tls/...``, ``udp/...``, ``quic/...``) are found in
README.md, docs/*.md, docs/agent.toml and docs/deploy/, and checked by the bus's own
check (:func:`swarm.bus.config.parse_endpoint`) and by Zenoh's
(``zenoh.Config.insert_json5``). Autopilot URLs (``udpin:HOST:PORT``, ``tcp:...``, a
serial ``/dev/...,BAUD``) are checked by the agent's
(:func:`agents.vehicles.mavlink_url.parse_vehicle_url`). Dask scheduler addresses
(``tcp://HOST:8786``) by the cluster's (:func:`swarm.pce.cluster.check_scheduler_address`).
The loopback ones are opened:
Zenoh listens on their host (port 0: no fixed port is taken), pymavlink opens the UDP and
TCP ones.

A string that is a placeholder (``tls/HOST:PORT``) is checked with the placeholder filled
in; one that is another tool's syntax or a deliberately bad example is listed below with
the reason, and must still be in the docs (so the lists do not go stale).
"""

from __future__ import annotations

import json
import re
import socket
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from agents.vehicles.mavlink_url import parse_vehicle_url
from swarm.bus.config import BusConfig, BusConfigError, open_session, parse_endpoint

ROOT = Path(__file__).resolve().parents[1]
DOCS = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    ROOT / "docs" / "agent.toml",
    *sorted((ROOT / "docs" / "deploy").iterdir()),
]
_END = r"[^\s`'\"(),;<>]"
ZENOH_RE = re.compile(rf"(?<![\w/.-])(?:tcp|udp|tls|quic)/{_END}+")
VEHICLE_RE = re.compile(
    # "scheme://" is another tool's form (MAVSDK's udpin://, Dask's tcp://): never pymavlink's
    rf"(?<![\w/.-])(?:udp|udpin|udpout|udpbcast|tcp|tcpin|serial):(?!//){_END}+"
    rf"|(?<![\w.-])/dev/tty{_END}+(?:,\d+)?"  # a serial device, and its baud after a comma
)
DASK_RE = re.compile(rf"(?<![\w/.-])tcp://{_END}+")
#: Placeholders of the docs, and what stands in for them in the check.
PLACEHOLDERS = {
    "SCHEDULER": "scheduler.local", "HOST": "ground.local", "PORT": "7447", "GROUND": "10.0.0.1",
    "{port}": "14550",
}  # fmt: skip
#: Strings in the docs that are not ours to accept, and why.
NOT_OURS = {
    "tcp://127.0.0.1:9": "the silent scheduler of docs/scale.md's error example (nothing listens)",
    "tcp/nowhere": "the bad endpoint of docs/bus.md's error example: it must be refused",
}
LOOPBACK = ("127.0.0.1", "localhost", "[::1]")


@dataclass(frozen=True)
class Found:
    doc: str
    line: int
    kind: str  # "zenoh", "vehicle" or "dask"
    text: str

    def __str__(self) -> str:
        return f"{self.doc}:{self.line}:{self.text}"

    @property
    def filled(self) -> str:
        out = self.text
        for name, value in PLACEHOLDERS.items():
            out = out.replace(name, value)
        return out


def find_all() -> list[Found]:
    out: list[Found] = []
    for doc in DOCS:
        for n, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            for kind, rx in (("zenoh", ZENOH_RE), ("vehicle", VEHICLE_RE), ("dask", DASK_RE)):
                for m in rx.finditer(line):
                    text = m.group(0).rstrip(".:")  # the end of a sentence
                    if text.endswith("]") and "[" not in text:
                        text = text[:-1]  # the end of a list: ["tcp/..."]
                    out.append(Found(str(doc.relative_to(ROOT)), n, kind, text))
    return out


FOUND = find_all()
ZENOH = [f for f in FOUND if f.kind == "zenoh" and f.text not in NOT_OURS]
VEHICLE = [f for f in FOUND if f.kind == "vehicle" and f.text not in NOT_OURS]
DASK = [f for f in FOUND if f.kind == "dask" and f.text not in NOT_OURS]


def test_the_strings_are_found_and_the_exceptions_are_still_there() -> None:
    texts = {f.text for f in FOUND}
    # the extraction finds what the docs are known to hold (a regex that finds nothing
    # would make every other test here pass)
    for known in ("tcp/127.0.0.1:7450", "tls/127.0.0.1:7447", "tcp/[::]:7447",
                  "/dev/ttyAMA0,921600", "udpout:192.168.1.10:14550", "tcp:127.0.0.1:5760",
                  "udp:127.0.0.1:14550", "tcp://SCHEDULER:8786"):  # fmt: skip
        assert known in texts, known
    assert set(NOT_OURS) <= texts, set(NOT_OURS) - texts
    with pytest.raises(BusConfigError):
        parse_endpoint("tcp/nowhere")


@pytest.mark.parametrize("found", ZENOH, ids=str)
def test_zenoh_endpoint_is_accepted(found: Found) -> None:
    endpoint = found.filled
    assert parse_endpoint(endpoint, listen=True) == endpoint
    zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))  # Zenoh's check


@pytest.mark.parametrize("found", VEHICLE, ids=str)
def test_vehicle_url_is_accepted(found: Found) -> None:
    parse_vehicle_url(found.filled)


@pytest.mark.parametrize("found", DASK, ids=str)
def test_dask_scheduler_address_is_accepted(found: Found) -> None:
    from swarm.pce.cluster import check_scheduler_address

    assert check_scheduler_address(found.filled) == found.filled


def _host_port(endpoint: str) -> tuple[str, str]:
    rest = endpoint.split("/", 1)[1]
    host, _, port = rest.rpartition(":")
    return host, port


def test_the_loopback_zenoh_endpoints_open() -> None:
    """Listen on the host of every loopback tcp/ and udp/ endpoint (port 0). tls/ and quic/
    need a mission's certificates: tests/integration/test_security.py and test_bus_quic.py
    open those."""
    hosts = sorted(
        {
            f"{f.filled.split('/')[0]}/{_host_port(f.filled)[0]}:0"
            for f in ZENOH
            if not f.filled.startswith(("tls/", "quic/")) and _host_port(f.filled)[0] in LOOPBACK
        }
    )
    assert hosts, "no loopback endpoint in the docs"
    session = open_session(BusConfig(listen=hosts))
    session.close()


def test_the_loopback_vehicle_urls_open() -> None:
    from pymavlink import mavutil

    opened = 0
    for f in VEHICLE:
        url = parse_vehicle_url(f.filled)
        if url.host not in LOOPBACK:
            continue
        if url.scheme in ("udp", "udpin"):  # listens: on the same host, any free port
            conn = mavutil.mavudp(f"{url.host}:0", input=True)
        elif url.scheme == "udpout":  # sends only when spoken to: nothing goes out here
            conn = mavutil.mavudp(f"{url.host}:{url.port}", input=False)
        elif url.scheme == "tcp":  # connects: to a listener of ours on the same host
            with socket.create_server((url.host, 0)) as server:
                conn = mavutil.mavtcp(f"{url.host}:{server.getsockname()[1]}", retries=0)
                server.accept()[0].close()
        else:
            continue
        conn.close()
        opened += 1
    assert opened >= 3  # udp:127.0.0.1:14550, udpout:127.0.0.1:14551, tcp:127.0.0.1:5760
