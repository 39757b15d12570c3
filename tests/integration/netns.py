"""Network namespaces for link tests: hosts, veth links, processes inside, link cuts.

A :class:`Netns` is a small virtual network on one machine. Every host is a
Linux network namespace with its loopback up and IP forwarding off; every
link is a veth pair between two hosts with a /30 subnet of its own, so a
packet leaves a host only on the link to the host it is addressed to (no
host routes for another)::

    with Netns() as net:
        net.add_host("g"); net.add_host("a")
        link = net.link("g", "a", "10.77.1.0/30")   # g: 10.77.1.1, a: 10.77.1.2
        proc = net.popen("a", [sys.executable, "-m", "swarm.cli", "agent", ...])
        net.cut("a", "g")      # nftables drop rule on a's interface to g, both ways
        net.restore("a", "g")  # delete the rule
    # processes killed (their process groups), namespaces deleted

A cut is a firewall drop, not a link down: packets vanish, nothing is reset,
so the peers only learn it when their lease runs out (Zenoh: about 1 s).
This kernel has no netem, so there is no delay or rate shaping here.

Names are unique per run (``fsw<pid>x<n>-<host>``), only addresses inside
these namespaces are used, and :meth:`Netns.close` (also on errors, and from
the context manager) kills what runs inside and deletes the namespaces; the
veths go with them. Namespaces left by a run that was killed (its pid is gone)
are deleted the next time one is created.

Everything needs root, ``ip`` (iproute2) and ``nft``: :func:`unavailable`
says why not, for ``pytest.skip``.
"""

from __future__ import annotations

import ipaddress
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

__all__ = ["Link", "Netns", "NetnsError", "unavailable"]

_PREFIX = "fsw"
_NAME_RE = re.compile(rf"^{_PREFIX}(\d+)x\d+-")
_counter = itertools.count()
_CUT_TABLE = "floodswarm_cut"


class NetnsError(RuntimeError):
    """A namespace command failed (the message has the command and its stderr)."""


def _run(argv: Sequence[str], *, input_text: str | None = None, check: bool = True) -> str:
    res = subprocess.run(list(argv), input=input_text, capture_output=True, text=True, timeout=30)
    if check and res.returncode != 0:
        raise NetnsError(f"{' '.join(argv)}: exit {res.returncode}: {res.stderr.strip()}")
    return res.stdout


def unavailable() -> str | None:
    """Why namespace tests cannot run here (None: they can).

    Checks Linux, root, ``ip`` and ``nft``, then creates and deletes one
    namespace with an nftables table, which fails in containers without
    ``CAP_SYS_ADMIN`` / ``CAP_NET_ADMIN``.
    """
    if not sys.platform.startswith("linux"):
        return f"network namespaces need Linux (this is {sys.platform})"
    if os.geteuid() != 0:
        return "network namespaces need root (run the tests as root to include them)"
    for tool, pkg in (("ip", "iproute2"), ("nft", "nftables")):
        if shutil.which(tool) is None:
            return f"`{tool}` not found (install {pkg})"
    name = f"{_PREFIX}{os.getpid()}x{next(_counter)}-probe"
    try:
        _run(["ip", "netns", "add", name])
    except (NetnsError, OSError, subprocess.TimeoutExpired) as e:
        return f"cannot create a network namespace: {e}"
    try:
        _run(
            ["ip", "netns", "exec", name, "nft", "-f", "-"],
            input_text=f"table inet {_CUT_TABLE} {{ }}\n",
        )
    except (NetnsError, OSError, subprocess.TimeoutExpired) as e:
        return f"nftables does not work in a network namespace: {e}"
    finally:
        _run(["ip", "netns", "del", name], check=False)
    return None


def _sweep_stale() -> None:
    """Delete namespaces of earlier runs whose process is gone."""
    for line in _run(["ip", "netns", "list"], check=False).splitlines():
        name = line.split()[0] if line.split() else ""
        m = _NAME_RE.match(name)
        if m is None:
            continue
        pid = int(m.group(1))
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            _run(["ip", "netns", "del", name], check=False)
        except PermissionError:
            pass


@dataclass(frozen=True)
class Link:
    """One veth link: each end's host, interface name and address (a /30 or wider)."""

    a: str
    b: str
    a_if: str
    b_if: str
    a_ip: str
    b_ip: str
    prefixlen: int


class Netns:
    """A virtual network of namespaces (module docstring); close it, or use ``with``."""

    def __init__(self) -> None:
        _sweep_stale()
        self.tag = f"{_PREFIX}{os.getpid()}x{next(_counter)}"
        self.hosts: dict[str, str] = {}  # host -> namespace name
        self.links: list[Link] = []
        self._cuts: set[tuple[str, str]] = set()
        self._procs: list[subprocess.Popen[Any]] = []
        self._closed = False

    # ------------------------------------------------------------------ building
    def add_host(self, host: str) -> str:
        """Create host ``host`` (a namespace with lo up, forwarding off); its namespace name."""
        if not re.fullmatch(r"[a-z][a-z0-9]{0,5}", host):
            raise ValueError(f"host name {host!r}: 1-6 lowercase letters or digits")
        if host in self.hosts:
            raise ValueError(f"host {host!r} exists")
        ns = f"{self.tag}-{host}"
        _run(["ip", "netns", "add", ns])
        self.hosts[host] = ns
        _run(["ip", "-n", ns, "link", "set", "lo", "up"])
        self.exec(host, ["sysctl", "-qw", "net.ipv4.ip_forward=0"])
        self.exec(host, ["sysctl", "-qw", "net.ipv6.conf.all.forwarding=0"])
        return ns

    def link(self, a: str, b: str, subnet: str) -> Link:
        """A veth pair between hosts ``a`` and ``b`` on ``subnet`` (a: first address, b: second).

        The interface on ``a`` is named ``to-<b>`` and the one on ``b``
        ``to-<a>``; both are created inside their namespaces.
        """
        net = ipaddress.ip_network(subnet)
        hosts = list(net.hosts())
        if len(hosts) < 2:
            raise ValueError(f"subnet {subnet}: needs 2 host addresses")
        a_if, b_if = f"to-{b}", f"to-{a}"
        ns_a, ns_b = self.hosts[a], self.hosts[b]
        _run(["ip", "link", "add", a_if, "netns", ns_a, "type", "veth",
              "peer", "name", b_if, "netns", ns_b])  # fmt: skip
        link = Link(a, b, a_if, b_if, str(hosts[0]), str(hosts[1]), net.prefixlen)
        for ns, ifname, ip in ((ns_a, a_if, link.a_ip), (ns_b, b_if, link.b_ip)):
            _run(["ip", "-n", ns, "addr", "add", f"{ip}/{net.prefixlen}", "dev", ifname])
            _run(["ip", "-n", ns, "link", "set", ifname, "up"])
        self.links.append(link)
        return link

    def _link(self, host: str, peer: str) -> Link:
        for link in self.links:
            if {link.a, link.b} == {host, peer}:
                return link
        raise KeyError(f"no link between {host!r} and {peer!r}")

    def address(self, host: str, peer: str) -> str:
        """``host``'s address on its link to ``peer``."""
        link = self._link(host, peer)
        return link.a_ip if host == link.a else link.b_ip

    def iface(self, host: str, peer: str) -> str:
        """``host``'s interface on its link to ``peer``."""
        link = self._link(host, peer)
        return link.a_if if host == link.a else link.b_if

    # ------------------------------------------------------------------ running
    def command(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` wrapped to run inside ``host`` (``ip netns exec``)."""
        return ["ip", "netns", "exec", self.hosts[host], *argv]

    def exec(self, host: str, argv: Sequence[str], *, input_text: str | None = None) -> str:
        """Run ``argv`` inside ``host`` to completion; its stdout (NetnsError if it fails)."""
        return _run(self.command(host, argv), input_text=input_text)

    def popen(
        self,
        host: str,
        argv: Sequence[str],
        *,
        stdout: IO[Any] | int | None = None,
        stderr: IO[Any] | int | None = None,
        env: dict[str, str] | None = None,
        cwd: str | Path | None = None,
    ) -> subprocess.Popen[Any]:
        """Start ``argv`` inside ``host`` in its own process group (killed by :meth:`close`).

        ``ip netns exec`` execs the command, so the pid is the command's.
        """
        proc = subprocess.Popen(
            self.command(host, argv),
            stdout=stdout,
            stderr=stderr,
            env=env,
            cwd=cwd,
            start_new_session=True,
        )
        self._procs.append(proc)
        return proc

    # ------------------------------------------------------------------ faults
    def cut(self, host: str, peer: str) -> None:
        """Drop every packet in and out of ``host``'s interface to ``peer`` (nftables)."""
        ifname = self.iface(host, peer)
        table = f"{_CUT_TABLE}_{ifname.replace('-', '_')}"
        rules = (
            f"table inet {table} {{\n"
            f"  chain input {{ type filter hook input priority -300; policy accept;"
            f' iifname "{ifname}" drop; }}\n'
            f"  chain output {{ type filter hook output priority -300; policy accept;"
            f' oifname "{ifname}" drop; }}\n'
            f"}}\n"
        )
        self.exec(host, ["nft", "-f", "-"], input_text=rules)
        self._cuts.add((host, table))

    def restore(self, host: str, peer: str) -> None:
        """Remove the drop rule of :meth:`cut`."""
        table = f"{_CUT_TABLE}_{self.iface(host, peer).replace('-', '_')}"
        self.exec(host, ["nft", "delete", "table", "inet", table])
        self._cuts.discard((host, table))

    def is_cut(self, host: str, peer: str) -> bool:
        """Whether ``host``'s drop rule towards ``peer`` is in place (asks nftables)."""
        table = f"{_CUT_TABLE}_{self.iface(host, peer).replace('-', '_')}"
        out = _run(self.command(host, ["nft", "list", "tables"]), check=False)
        return f"inet {table}" in out

    # ------------------------------------------------------------------ teardown
    def kill_all(self) -> None:
        """SIGKILL the process group of every process started here, and reap them."""
        for proc in self._procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass

    def close(self) -> None:
        """Kill the processes, delete the namespaces (and with them the veths); idempotent."""
        if self._closed:
            return
        self._closed = True
        self.kill_all()
        errors = []
        for ns in self.hosts.values():
            try:
                _run(["ip", "netns", "del", ns])
            except (NetnsError, subprocess.TimeoutExpired) as e:
                errors.append(str(e))
        if errors:
            raise NetnsError("; ".join(errors))

    def __enter__(self) -> Netns:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
