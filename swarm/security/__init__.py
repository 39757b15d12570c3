"""Who may join the swarm, and data nobody can forge.

Three layers, all set up by ``swarm keys init`` (:func:`~swarm.security.pki.init_keys`):

1. **Mutual TLS** on every link (:attr:`swarm.bus.config.BusConfig.tls`): a node
   without a certificate of the mission's CA cannot even connect.
2. **Access control** on the ground's router (:func:`access_control`): what
   comes in from an agent's or the world's certificate may not be written on
   the ground's keys; the world may not write agents' keys, nor agents the
   world's. Zenoh matches the last hop only, so a router cannot tell data it
   relays from data it forges; hence:
3. **Signed payloads** (:mod:`swarm.security.signing`), end to end:
   :class:`PayloadSecurity` seals what a node publishes and checks what it
   receives against the mission's roster.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from swarm.bus.keys import PREFIX
from swarm.messages import Message
from swarm.security.pki import ROLES, KeysError, init_keys
from swarm.security.signing import Roster, Signer, Verifier, load_signer, may_write

__all__ = [
    "ROLES",
    "KeysError",
    "PayloadSecurity",
    "Roster",
    "Signer",
    "Verifier",
    "access_control",
    "init_keys",
    "may_write",
]


class PayloadSecurity:
    """Seal outgoing payloads as this node; open and check incoming ones.

    Parameters
    ----------
    signer : Signer
        This node's key.
    verifier : Verifier
        The mission's roster and the time window.
    """

    def __init__(self, signer: Signer, verifier: Verifier) -> None:
        self.signer = signer
        self.verifier = verifier

    @classmethod
    def from_settings(
        cls, signing: Mapping[str, Any], *, mission: str, node_id: str, role: str
    ) -> PayloadSecurity:
        """From a bus config's ``signing`` section; checks this node against the roster.

        Raises
        ------
        KeysError
            Unreadable keys, another mission's roster, this node not in it or
            under another role, or a signing key that is not the roster's.
        """
        roster = Roster.load(signing["roster"])
        if roster.mission != mission:
            raise KeysError(f"roster is of mission {roster.mission!r}, not {mission!r}")
        entry = roster.nodes.get(node_id)
        if entry is None:
            raise KeysError(f"node {node_id!r} is not in the mission's roster")
        if entry[0] != role:
            raise KeysError(f"node {node_id!r} has the role {entry[0]} in the roster, not {role}")
        signer = load_signer(node_id, signing["key"])
        if signer.public_bytes() != bytes(entry[1]):
            raise KeysError(f"signing key {signing['key']} is not {node_id}'s key in the roster")
        return cls(signer, Verifier(roster, window_s=float(signing.get("window_s", 120.0))))

    def seal(self, key: str, payload: bytes) -> bytes:
        return self.signer.seal(key, payload)

    def open(self, key: str, data: bytes | bytearray | memoryview) -> tuple[str, bytes]:
        return self.verifier.open(key, data)

    def check(self, key: str, signer: str, msg: Message, *, fresh: bool = True) -> None:
        if fresh:
            self.verifier.check(key, signer, msg)
        elif msg.src != signer:
            from swarm.messages import DecodeError

            raise DecodeError("unauthorized", f"src {msg.src!r} is not the signer {signer!r}")


def access_control(roster: Roster, mission: str, role: str) -> dict[str, Any] | None:
    """Zenoh's ``access_control`` section for a node of ``role``, None where none applies.

    On the ground (every link of the mission meets there): ingress ``put``,
    ``delete`` and ``reply`` from an agent's certificate are denied on the
    ground's keys, the clock and the world's keys; from the world's, on the
    ground's and the agents' keys. Agents relay for each other and for the
    ground, so their routers forward everything; the signatures decide there.
    """
    if role != "ground":
        return None
    base = f"{PREFIX}/{mission}"
    agents = sorted(n for n, (r, _) in roster.nodes.items() if r == "agent")
    worlds = sorted(n for n, (r, _) in roster.nodes.items() if r == "world")
    monitors = sorted(n for n, (r, _) in roster.nodes.items() if r == "monitor")
    deny = {"messages": ["put", "delete", "reply"], "flows": ["ingress"], "permission": "deny"}
    rules = [
        {"id": "not-ground", **deny, "key_exprs": [f"{base}/ground/**"]},
        {"id": "not-world", **deny, "key_exprs": [f"{base}/world/**", f"{base}/clock"]},
        {"id": "not-agent", **deny, "key_exprs": [f"{base}/agent/**"]},
        {"id": "nothing", **deny, "key_exprs": [f"{base}/**"]},
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    if agents:
        subjects.append({"id": "agents", "cert_common_names": agents})
        policies.append({"rules": ["not-ground", "not-world"], "subjects": ["agents"]})
    if worlds:
        subjects.append({"id": "worlds", "cert_common_names": worlds})
        policies.append({"rules": ["not-ground", "not-agent"], "subjects": ["worlds"]})
    if monitors:
        subjects.append({"id": "monitors", "cert_common_names": monitors})
        policies.append({"rules": ["nothing"], "subjects": ["monitors"]})
    if not policies:
        return None
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
