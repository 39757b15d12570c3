"""Signed payloads: every message signed by its origin, verified by every receiver.

Zenoh's access control sees only the last hop, so a UAV relaying for another
could alter what it forwards. Every payload on the bus is therefore sealed by
the node that wrote it, and checked end to end by every node that reads it,
whatever routers it crossed.

Envelope (:meth:`Signer.seal`)::

    b"FSG1" | len(signer) (1 byte) | signer id (ASCII) | Ed25519 signature (64 bytes) | message

The signature covers ``b"floodswarm-sig-v1\\0" + key + b"\\0" + message``: the
key binds a payload to the key it was published on, so a valid message cannot
be replayed on another key (another agent's, another mission's).

A receiver (:meth:`Verifier.open`, then :meth:`Verifier.check`) drops and
counts, by reason:

``unsigned``
    no envelope (a node without keys, or an insecure one);
``unknown_signer``
    a signer not in the mission's roster;
``bad_signature``
    the signature does not verify (altered on the way, or forged);
``unauthorized``
    the signer may not write this key (:func:`may_write`): only the ground
    writes ``ground/*``; an agent writes only ``agent/<its id>/*``; the world
    writes ``world/*`` and the clock; or the message's ``src`` is not the
    signer;
``replayed``
    a message older (or newer) than ``window_s`` by the receiver's clock, on a
    key whose messages are always fresh (states, plans, drifter fixes, the
    clock). An exact repeat of a message already delivered is dropped by the
    bus's de-duplication of (key, source, sequence) and counted as a
    duplicate. What the reliable publishers' caches hand to a late joiner may
    be old, and is idempotent instead: estimates by version, the database and
    chunked estimates by their content hash, commands, drops, measurements and acks by their ids (the
    ground stores each id once, an agent applies each command once).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from swarm.bus.keys import KeyExprError, Topic, parse_key
from swarm.messages import DecodeError, Message, is_valid_id
from swarm.security.pki import ROLES, KeysError

__all__ = [
    "MAGIC",
    "SIGNATURE_REASONS",
    "Roster",
    "Signer",
    "Verifier",
    "load_signer",
    "may_write",
]

MAGIC = b"FSG1"
_CONTEXT = b"floodswarm-sig-v1\0"
_SIG = 64
#: Reasons a receiver drops a payload for (counted like decode errors).
SIGNATURE_REASONS = ("unsigned", "unknown_signer", "bad_signature", "unauthorized", "replayed")
#: Topics whose messages may come old from a cache (not held to the time window).
CACHED_TOPICS = frozenset(
    {Topic.ESTIMATE, Topic.ESTIMATE_ANNOUNCE, Topic.ESTIMATE_CHUNK, Topic.DATABASE, Topic.CHUNK,
     Topic.COMMAND, Topic.DROP, Topic.MEASUREMENT, Topic.ACK}
)  # fmt: skip


def _message(key: str, payload: bytes) -> bytes:
    return _CONTEXT + key.encode() + b"\0" + payload


#: keys repeat (one per topic and node): parse each once
_parse = lru_cache(maxsize=4096)(parse_key)


def may_write(role: str, node: str, key: str) -> bool:
    """Whether node ``node`` of role ``role`` may be the origin of a message on ``key``."""
    try:
        parsed = _parse(key)
    except KeyExprError:
        return False
    t = parsed.topic
    if t in (Topic.ESTIMATE, Topic.ESTIMATE_ANNOUNCE, Topic.ESTIMATE_CHUNK, Topic.DATABASE,
             Topic.CHUNK, Topic.ACK, Topic.COMMAND):  # fmt: skip
        return role == "ground"
    if t in (Topic.STATE, Topic.PLAN, Topic.DROP, Topic.MEASUREMENT):
        return role == "agent" and parsed.node == node
    if t is Topic.CLOCK:
        return role in ("world", "ground")
    if t is Topic.DRIFTER:
        # a drifter fix is the world's answer; the query that asks carries the agent's drop
        return role in ("world", "agent")
    return False


@dataclass(frozen=True)
class Roster:
    """The mission's nodes: id -> (role, Ed25519 public key)."""

    mission: str
    nodes: Mapping[str, tuple[str, Any]]

    @classmethod
    def load(cls, path: str | Path) -> Roster:
        """Read ``roster.json`` (:mod:`swarm.security.pki`).

        Raises
        ------
        KeysError
            Unreadable, not a roster, a bad id, role or key (named).
        """
        from nacl.exceptions import CryptoError
        from nacl.signing import VerifyKey

        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise KeysError(f"roster {p}: cannot read: {exc}") from None
        if not isinstance(data, dict) or data.get("version") != 1:
            raise KeysError(f"roster {p}: not a version 1 roster")
        mission = data.get("mission")
        nodes = data.get("nodes")
        if not isinstance(mission, str) or not is_valid_id(mission) or not isinstance(nodes, dict):
            raise KeysError(f"roster {p}: needs 'mission' (an id) and 'nodes' (a map)")
        out: dict[str, tuple[str, Any]] = {}
        for node, entry in nodes.items():
            if not is_valid_id(node) or not isinstance(entry, dict):
                raise KeysError(f"roster {p}: bad node entry {node!r}")
            role, key = entry.get("role"), entry.get("ed25519")
            if role not in ROLES:
                raise KeysError(f"roster {p}: node {node}: role {role!r} is not one of {ROLES}")
            try:
                raw = bytes.fromhex(key) if isinstance(key, str) else b""
                if len(raw) != 32:
                    raise ValueError("not 32 bytes")
                pub = VerifyKey(raw)
            except (ValueError, TypeError, CryptoError):
                raise KeysError(f"roster {p}: node {node}: not an Ed25519 public key") from None
            out[node] = (role, pub)
        return cls(mission, out)

    def role(self, node: str) -> str | None:
        entry = self.nodes.get(node)
        return None if entry is None else entry[0]


class Signer:
    """Seals payloads as node ``node_id`` with its Ed25519 private key (a PyNaCl
    ``SigningKey``: libsodium signs and verifies in about 60 % of OpenSSL's time here)."""

    def __init__(self, node_id: str, private_key: Any) -> None:
        if not is_valid_id(node_id):
            raise KeysError(f"signer {node_id!r} is not an id")
        self.node_id = node_id
        self._key = private_key
        self._head = MAGIC + bytes([len(node_id)]) + node_id.encode()

    def seal(self, key: str, payload: bytes) -> bytes:
        """The envelope of ``payload`` published on ``key``."""
        sig = self._key.sign(_message(key, payload)).signature
        return self._head + sig + payload

    def public_bytes(self) -> bytes:
        """The raw 32-byte public key."""
        return bytes(self._key.verify_key)


def load_signer(node_id: str, path: str | Path) -> Signer:
    """The :class:`Signer` of ``node_id`` from its ``sign.key`` (PKCS#8 PEM).

    Raises
    ------
    KeysError
        Unreadable, or not an Ed25519 private key.
    """
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from nacl.signing import SigningKey

    p = Path(path)
    try:
        key = serialization.load_pem_private_key(p.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise KeysError(f"signing key {p}: cannot load: {exc}") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise KeysError(f"signing key {p}: not an Ed25519 key")
    seed = key.private_bytes(
        serialization.Encoding.Raw, serialization.PrivateFormat.Raw, serialization.NoEncryption()
    )
    return Signer(node_id, SigningKey(seed))


class Verifier:
    """Opens envelopes and checks them against the roster (module docstring).

    Parameters
    ----------
    roster : Roster
        The mission's nodes and keys.
    window_s : float
        Largest age (either way) of a message on a fresh-only key, s.
    clock : callable
        Unix time.
    """

    def __init__(
        self, roster: Roster, *, window_s: float = 120.0, clock: Callable[[], float] | None = None
    ) -> None:
        import time

        self.roster = roster
        self.window_s = float(window_s)
        self._clock = clock or time.time

    def open(self, key: str, data: bytes | bytearray | memoryview) -> tuple[str, bytes]:
        """(signer, message bytes) of an envelope on ``key``.

        Raises
        ------
        DecodeError
            Reason ``unsigned``, ``unknown_signer``, ``bad_signature`` or ``unauthorized``.
        """
        from nacl.exceptions import BadSignatureError

        raw = bytes(data)
        if len(raw) < 5 + _SIG or raw[:4] != MAGIC:
            raise DecodeError("unsigned", "no signature envelope")
        n = raw[4]
        end = 5 + n
        if n == 0 or len(raw) < end + _SIG:
            raise DecodeError("unsigned", "truncated signature envelope")
        try:
            signer = raw[5:end].decode("ascii")
        except UnicodeDecodeError:
            raise DecodeError("unsigned", "signer id is not ASCII") from None
        entry = self.roster.nodes.get(signer)
        if entry is None:
            raise DecodeError("unknown_signer", f"signer {signer[:64]!r} is not in the roster")
        sig, body = raw[end : end + _SIG], raw[end + _SIG :]
        try:
            entry[1].verify(_message(key, body), sig)
        except BadSignatureError:
            raise DecodeError("bad_signature", f"signature of {signer} does not verify") from None
        if not may_write(entry[0], signer, key):
            raise DecodeError("unauthorized", f"{signer} ({entry[0]}) may not write this key")
        return signer, body

    def check(self, key: str, signer: str, msg: Message) -> None:
        """Checks of the decoded message: its ``src`` is the signer, and it is fresh.

        Raises
        ------
        DecodeError
            Reason ``unauthorized`` or ``replayed``.
        """
        if msg.src != signer:
            raise DecodeError("unauthorized", f"src {msg.src!r} is not the signer {signer!r}")
        try:
            topic = _parse(key).topic
        except KeyExprError:  # decode_on refused it before
            return
        if topic is Topic.DRIFTER and type(msg).__name__ == "DrifterFix":
            if self.roster.role(signer) != "world":
                raise DecodeError("unauthorized", f"a drifter fix from {signer}, not the world")
        if topic in CACHED_TOPICS:
            return
        age = self._clock() - msg.time
        if abs(age) > self.window_s:
            raise DecodeError(
                "replayed", f"{type(msg).__name__} from {signer} is {age:+.0f} s old"
                f" (window {self.window_s:g} s)",
            )  # fmt: skip
