"""Mission keys: a CA, a TLS certificate per node, an Ed25519 signing key per node, the roster.

``swarm keys init`` (:func:`init_keys`) writes, under one folder::

    ca.pem                 the mission CA's certificate (every node trusts it)
    ca.key                 the CA's private key (keep it off the aircraft)
    roster.json            node id -> role and Ed25519 public key (every node reads it)
    <node>/tls.pem         the node's certificate, CN = node id, signed by the CA
    <node>/tls.key         its private key
    <node>/sign.key        its Ed25519 signing key (PKCS#8 PEM)
    <node>/bus.json5       a bus settings file pointing at the above (``--bus-config``)

Certificates are ECDSA P-256, valid ``days`` days, for both TLS server and
client authentication (every node is a router: it listens and connects).
Their subject alternative names are the node id, ``localhost``, 127.0.0.1 and
any ``--host`` given, so a node can be reached by its compose service name or
on loopback. Private keys are written 0600. Nothing is overwritten: a folder
that holds keys already is refused (:class:`KeysError`).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm.messages import is_valid_id
from swarm.security.errors import KeysError

if TYPE_CHECKING:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

__all__ = ["ROLES", "KeysError", "MissionKeys", "add_arguments", "init_keys", "node_bus_settings",
           "run"]  # fmt: skip

#: Roles a node of the roster may have (a monitor only listens: it may write nothing).
ROLES = ("ground", "agent", "world", "monitor")


@dataclass(frozen=True)
class MissionKeys:
    """Where :func:`init_keys` put a mission's keys."""

    root: Path
    mission: str
    nodes: Mapping[str, str]

    def node_dir(self, node: str) -> Path:
        return self.root / node

    def bus_config(self, node: str) -> Path:
        return self.root / node / "bus.json5"


def _write(path: Path, data: bytes, *, secret: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
    fd = os.open(path, flags, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def node_bus_settings(root: Path, node: str) -> dict[str, Any]:
    """The security part of a node's bus settings, for ``<root>/<node>/bus.json5``: paths
    relative to that file's folder (the folder can move, to a companion computer too)."""
    return {
        "tls": {"ca": "../ca.pem", "cert": "tls.pem", "key": "tls.key"},
        "signing": {"key": "sign.key", "roster": "../roster.json"},
    }


def init_keys(
    root: str | Path,
    mission: str,
    nodes: Mapping[str, str],
    *,
    days: int = 30,
    hosts: Sequence[str] = (),
) -> MissionKeys:
    """Create a mission's CA, node certificates, signing keys and roster (module docstring).

    Parameters
    ----------
    root : path
        Folder to write (created; must not hold keys already).
    mission : str
        Mission id (in the CA's name and the roster).
    nodes : mapping
        Node id -> role (:data:`ROLES`); exactly one ``ground``.
    days : int
        Validity of the certificates.
    hosts : sequence of str
        Extra DNS names or IP addresses for every certificate.

    Raises
    ------
    KeysError
        A bad id, role, count of ground stations or validity, or keys there already.
    """
    from cryptography.hazmat.primitives import serialization

    _check_init(mission, nodes, days)
    out = Path(root)
    if (out / "ca.pem").exists() or (out / "roster.json").exists():
        raise KeysError(f"{out}: holds mission keys already (remove the folder to start over)")
    sans = _alt_names(hosts)
    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)  # a little clock skew
    until = now + dt.timedelta(days=days)
    pem = serialization.Encoding.PEM
    pkcs8 = serialization.PrivateFormat.PKCS8
    plain = serialization.NoEncryption()

    ca_key, ca_name, ca_cert = _make_ca(mission, now, until)
    try:
        _write(out / "ca.pem", ca_cert.public_bytes(pem))
        _write(out / "ca.key", ca_key.private_bytes(pem, pkcs8, plain), secret=True)
    except OSError as exc:
        raise KeysError(f"{out}: cannot write the keys: {exc.strerror or exc}") from None
    roster: dict[str, Any] = {"mission": mission, "version": 1, "nodes": {}}
    for node, role in nodes.items():
        pub = _make_node(out, node, role, ca_key, ca_name, sans, now, until)
        roster["nodes"][node] = {"role": role, "ed25519": pub.hex()}
    _write(out / "roster.json", (json.dumps(roster, indent=2) + "\n").encode())
    return MissionKeys(out, mission, dict(nodes))


def _check_init(mission: str, nodes: Mapping[str, str], days: int) -> None:
    """The mission id, the node ids and roles (one ground) and the validity, for init_keys."""
    if not is_valid_id(mission):
        raise KeysError(f"mission {mission!r} is not an id (1 to 64 of A-Z a-z 0-9 _ -)")
    if not nodes:
        raise KeysError("no nodes given")
    for node, role in nodes.items():
        if not is_valid_id(node):
            raise KeysError(f"node {node!r} is not an id (1 to 64 of A-Z a-z 0-9 _ -)")
        if role not in ROLES:
            raise KeysError(f"node {node}: role {role!r} is not one of {', '.join(ROLES)}")
    grounds = [n for n, r in nodes.items() if r == "ground"]
    if len(grounds) != 1:
        raise KeysError(f"a mission has exactly one ground station, got {len(grounds)}")
    if not 1 <= days <= 3650:
        raise KeysError(f"--days must be 1 to 3650, got {days}")


def _alt_names(hosts: Sequence[str]) -> list[x509.GeneralName]:
    """Subject alternative names of every certificate: localhost, 127.0.0.1 and ``hosts``."""
    from cryptography import x509

    sans: list[x509.GeneralName] = []
    for h in ("localhost", "127.0.0.1", *hosts):
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))
    return sans


def _make_ca(
    mission: str, now: dt.datetime, until: dt.datetime
) -> tuple[ec.EllipticCurvePrivateKey, x509.Name, x509.Certificate]:
    """The mission's CA: a P-256 key, its name and its self-signed certificate."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    ca_usage = x509.KeyUsage(
        digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
        key_encipherment=False, data_encipherment=False, key_agreement=False,
        encipher_only=False, decipher_only=False,
    )  # fmt: skip
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "floodswarm"),
            x509.NameAttribute(NameOID.COMMON_NAME, f"floodswarm mission {mission} CA"),
        ]
    )
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(ca_usage, critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )
    return ca_key, ca_name, ca_cert


def _make_node(
    out: Path,
    node: str,
    role: str,
    ca_key: ec.EllipticCurvePrivateKey,
    ca_name: x509.Name,
    sans: list[x509.GeneralName],
    now: dt.datetime,
    until: dt.datetime,
) -> bytes:
    """Write one node's TLS certificate and key, signing key and bus settings; its public key."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec, ed25519
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    pem = serialization.Encoding.PEM
    pkcs8 = serialization.PrivateFormat.PKCS8
    plain = serialization.NoEncryption()
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "floodswarm"),
            x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role),
            x509.NameAttribute(NameOID.COMMON_NAME, node),
        ]
    )
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName([x509.DNSName(node), *sans]), False)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    signing = ed25519.Ed25519PrivateKey.generate()
    pub = signing.public_key().public_bytes(
        serialization.Encoding.Raw, serialization.PublicFormat.Raw
    )
    d = out / node
    try:
        _write(d / "tls.pem", cert.public_bytes(pem))
        _write(d / "tls.key", key.private_bytes(pem, pkcs8, plain), secret=True)
        _write(d / "sign.key", signing.private_bytes(pem, pkcs8, plain), secret=True)
        settings = node_bus_settings(out, node)
        _write(d / "bus.json5", (json.dumps(settings, indent=2) + "\n").encode())
    except OSError as exc:
        raise KeysError(f"{d}: cannot write the keys: {exc.strerror or exc}") from None
    return pub


def add_arguments(p: Any) -> None:
    """Flags of ``swarm keys init``."""
    p.add_argument("--mission", required=True, help="mission id")
    p.add_argument("--out", required=True, help="folder to create (must not hold keys)")
    p.add_argument("--ground", default="ground", help="node id of the ground station")
    p.add_argument("--agents", default="uav1,uav2,uav3", help="agent ids, comma-separated")
    p.add_argument(
        "--slots", type=int, default=None, metavar="N",
        help="make N agent identities (SLOT-PREFIX1..N, instead of --agents) that agents claim "
        "at start (swarm agent --claim; docs/compose.md)",
    )  # fmt: skip
    p.add_argument("--slot-prefix", default="uav", help="id prefix of the --slots identities")
    p.add_argument("--world", default="world", help="node id of the simulated world ('' for none)")
    p.add_argument("--host", action="append", default=[],
                   help="extra DNS name or IP address in every certificate")  # fmt: skip
    p.add_argument("--days", type=int, default=30, help="validity of the certificates")
    p.add_argument(
        "--if-missing", action="store_true",
        help="keep the keys already in --out when they are of this mission and these nodes "
        "(exit 0); for a compose service that runs at every start",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON summary")


def _same_roster(path: Path, mission: str, nodes: Mapping[str, str]) -> bool:
    try:
        have = json.loads(path.read_text(encoding="utf-8"))
        roles = {n: e.get("role") for n, e in have.get("nodes", {}).items()}
    except (OSError, ValueError, AttributeError):
        return False
    return bool(have.get("mission") == mission and roles == dict(nodes))


def run(args: Any) -> dict[str, Any]:
    """``swarm keys init``: write the keys, return (and print) what was written."""
    from swarm.security.slots import SLOTS_FILE, slot_ids, write_slots

    nodes = {args.ground: "ground"}
    agents = (
        args.agents.split(",") if args.slots is None else slot_ids(args.slots, args.slot_prefix)
    )
    for a in (x.strip() for x in agents):
        if a:
            if a in nodes:
                raise KeysError(f"node {a!r} is given twice")
            nodes[a] = "agent"
    if args.world:
        if args.world in nodes:
            raise KeysError(f"node {args.world!r} is given twice")
        nodes[args.world] = "world"
    roster = Path(args.out) / "roster.json"
    kept = bool(args.if_missing and roster.exists())
    if kept:
        if not _same_roster(roster, args.mission, nodes):
            raise KeysError(f"{args.out}: holds keys of another mission or other nodes")
        keys = MissionKeys(Path(args.out), args.mission, nodes)
    else:
        keys = init_keys(args.out, args.mission, nodes, days=args.days, hosts=args.host)
    if args.slots is not None and not (kept and (keys.root / SLOTS_FILE).exists()):
        write_slots(keys.root, args.mission, [n for n, r in nodes.items() if r == "agent"])
    out = {
        "mission": args.mission,
        "root": str(keys.root),
        "kept": kept,
        "ca": str(keys.root / "ca.pem"),
        "roster": str(keys.root / "roster.json"),
        "nodes": {n: {"role": r, "bus_config": str(keys.bus_config(n))} for n, r in nodes.items()},
        "slots": args.slots,
    }
    if not args.json:
        said = "kept (there already)" if kept else "written"
        print(f"swarm keys: mission {args.mission}: CA, roster and {len(nodes)} nodes {said} in "
              f"{keys.root}")  # fmt: skip
        for n, r in nodes.items():
            print(f"  {n:<12} {r:<7} --bus-config {keys.bus_config(n)}")
        if args.slots is not None:
            print(f"  {args.slots} identity slots in {keys.root / SLOTS_FILE}: each "
                  f"`swarm agent --claim {keys.root}` takes a free one")  # fmt: skip
        print(f"  keep {keys.root / 'ca.key'} off the aircraft")
    return out
