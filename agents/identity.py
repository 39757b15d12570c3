"""An agent's identity and mesh address taken at start, for N copies of one agent service.

``swarm agent --claim KEYS`` (:func:`apply_claim`) takes a free identity slot of a key
folder (:func:`swarm.security.slots.claim_identity`): the agent id, its bus settings
file (``KEYS/<id>/bus.json5``) unless ``--bus-config`` names one, and with
``--start-cells`` the slot's start cell. ``--data-dir /data/{id}`` gives each identity
its own folder (:func:`agents.process.settings` fills in ``{id}``).

``--mesh-listen PROTO/NAME:PORT`` (:func:`mesh_endpoint`) listens on this host's own
address among NAME's: NAME is a DNS name that lists every UAV's address on the mesh
network (a Compose network alias that all the UAV containers share), so that the
locator peers learn by gossip (``--autoconnect``) is on the mesh, not on the ground link.
"""

from __future__ import annotations

import argparse
import logging
import socket
import time

from swarm.bus.config import BusConfigError, parse_endpoint
from swarm.errors import InputError

__all__ = ["apply_claim", "mesh_endpoint", "parse_start_cells"]

log = logging.getLogger(__name__)


def parse_start_cells(text: str) -> list[tuple[int, int]]:
    """``"27,12 27,30;20,22"`` -> ``[(27, 12), (27, 30), (20, 22)]`` (spaces or ``;``)."""
    cells: list[tuple[int, int]] = []
    for part in text.replace(";", " ").split():
        try:
            r, c = (int(v) for v in part.split(","))
        except ValueError:
            raise InputError(f"--start-cells {text!r}: {part!r} is not ROW,COL") from None
        cells.append((r, c))
    if not cells:
        raise InputError(f"--start-cells {text!r}: expected ROW,COL ROW,COL ...")
    return cells


def apply_claim(args: argparse.Namespace) -> None:
    """With ``--claim KEYS``: claim an identity and set ``args.id``, ``args.bus_config``
    (unless given) and, with ``--start-cells`` and no start given, ``args.start_cell``
    (the slot's entry, the list repeated when it is shorter than the slots).

    Raises
    ------
    ClaimError
        The identity cannot be claimed (one line: who holds it, or that none is free).
    """
    if not getattr(args, "claim", None):
        return
    from swarm.security.slots import claim_identity

    cells = parse_start_cells(args.start_cells) if args.start_cells else None
    claim = claim_identity(args.claim, args.claims_dir, holder=args.holder, want=args.id)
    args.id = claim.id
    if args.bus_config is None:
        args.bus_config = str(claim.bus_config(args.claim))
    if cells is not None and args.start_cell is None and args.start is None:
        r, c = cells[claim.index % len(cells)]
        args.start_cell = f"{r},{c}"
    how = "kept" if claim.kept else "claimed"
    log.info("agent %s: identity %s from %s (slot %d of %d, holder %s)", claim.id, how,
             args.claim, claim.index + 1, claim.count, claim.holder)  # fmt: skip


def _local(address: str, family: int) -> bool:
    """Whether ``address`` is one of this host's (it can be bound)."""
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((address, 0))
        except OSError:
            return False
    return True


def mesh_endpoint(text: str, *, timeout: float = 15.0) -> str:
    """``tls/uav-mesh:7448`` -> ``tls/10.5.0.4:7448``: this host's own address among those
    ``uav-mesh`` resolves to (retried up to ``timeout`` s while the name is not there yet).

    Raises
    ------
    InputError
        A malformed endpoint, or no address of the name is this host's (one line).
    """
    try:
        parse_endpoint(text, what="--mesh-listen endpoint", listen=True)
    except BusConfigError as exc:
        raise InputError(str(exc)) from None
    proto, _, rest = text.partition("/")
    name, _, port = rest.rpartition(":")
    end = time.monotonic() + timeout
    seen: list[str] = []
    while True:
        try:
            infos = socket.getaddrinfo(name.strip("[]"), None, proto=socket.IPPROTO_TCP)
        except socket.gaierror:
            infos = []
        seen = sorted({str(i[4][0]) for i in infos})
        for fam, *_, addr in infos:
            host = str(addr[0])
            if _local(host, fam):
                return f"{proto}/{f'[{host}]' if ':' in host else host}:{port}"
        if time.monotonic() >= end:
            break
        time.sleep(0.5)
    got = ", ".join(seen) if seen else "no address"
    raise InputError(
        f"--mesh-listen {text}: none of {name}'s addresses ({got}) is this host's "
        "(is this container on the mesh network, with that alias?)"
    )
