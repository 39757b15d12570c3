"""Identity slots: N agent identities made up front, each claimed by one holder at a time.

``swarm keys init --slots N`` makes the agents ``uav1`` .. ``uavN`` of the roster as
usual (a certificate and a signing key each) and lists them, in order, in
``slots.json``. An agent started with ``swarm agent --claim KEYS`` then takes the first
free one (:func:`claim_identity`): it creates ``<claims>/<id>`` exclusively
(``O_CREAT | O_EXCL``, atomic on one file system), with its holder's name in it. Its
holder is a name that stays the same across a restart of the same machine or container
(the host name by default: Compose keeps a container's host name across restarts), so a
restarted agent finds its claim and keeps its identity, its keys and its data folder.

A claim is only a way to hand out identities that the roster already holds. Who may
join is still decided by the security layer (docs/security.md): the mission CA's
certificate on every link, the roster's key behind every signature.

Errors::

    InputError
    └── KeysError
        └── ClaimError   no slots file, an identity held by another holder, no free slot,
                         a claims folder that cannot be written
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass
from pathlib import Path

from swarm.messages import is_valid_id
from swarm.security.errors import KeysError

__all__ = ["SLOTS_FILE", "Claim", "ClaimError", "claim_identity", "read_slots", "slot_ids",
           "write_slots"]  # fmt: skip

#: The file of a key folder that lists its claimable agent ids, in order.
SLOTS_FILE = "slots.json"


class ClaimError(KeysError):
    """An identity that cannot be claimed (held by another holder, none free, ...)."""


@dataclass(frozen=True)
class Claim:
    """An identity claimed from a key folder.

    Attributes
    ----------
    id : str
        The agent id (its keys are ``<keys>/<id>/``).
    index, count : int
        Its place among the slots (0-based) and how many there are.
    holder : str
        Who holds it.
    path : Path
        The claim file.
    kept : bool
        The holder held it already (a restart): nothing new was claimed.
    """

    id: str
    index: int
    count: int
    holder: str
    path: Path
    kept: bool

    def bus_config(self, keys: str | Path) -> Path:
        """The identity's bus settings file in ``keys`` (``swarm keys init`` wrote it)."""
        return Path(keys) / self.id / "bus.json5"


def slot_ids(count: int, prefix: str = "uav") -> list[str]:
    """``uav1`` .. ``uav<count>``.

    Raises
    ------
    KeysError
        ``count`` under 1 or over 999, or a prefix that makes no id.
    """
    if not 1 <= count <= 999:
        raise KeysError(f"--slots must be 1 to 999, got {count}")
    ids = [f"{prefix}{i}" for i in range(1, count + 1)]
    if not all(is_valid_id(i) for i in ids):
        raise KeysError(f"--slot-prefix {prefix!r} makes no ids (1 to 64 of A-Z a-z 0-9 _ -)")
    return ids


def write_slots(root: str | Path, mission: str, ids: list[str]) -> Path:
    """Write ``<root>/slots.json``: the claimable agent ids of ``mission``, in order."""
    path = Path(root) / SLOTS_FILE
    data = {"mission": mission, "version": 1, "slots": list(ids)}
    try:
        path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise KeysError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return path


def read_slots(root: str | Path) -> list[str]:
    """The claimable ids of a key folder, in order.

    Raises
    ------
    ClaimError
        No ``slots.json`` (keys made without ``--slots``), or not a list of ids.
    """
    path = Path(root) / SLOTS_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ClaimError(
            f"{root}: no {SLOTS_FILE}: make the keys with `swarm keys init --slots N`"
        ) from None
    except (OSError, ValueError) as exc:
        raise ClaimError(f"{path}: cannot read: {exc}") from None
    ids = data.get("slots") if isinstance(data, dict) else None
    if not isinstance(ids, list) or not ids or not all(is_valid_id(i) for i in ids):
        raise ClaimError(f"{path}: 'slots' is not a list of agent ids")
    return [str(i) for i in ids]


def _holder_of(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8").strip() or "(no name)"
    except OSError:
        return "(unreadable)"


def _take(path: Path, holder: str) -> bool:
    """Create the claim file exclusively; False when it exists already."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return False
    except OSError as exc:
        raise ClaimError(f"{path.parent}: cannot claim: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(holder + "\n")
    return True


def claim_identity(
    keys: str | Path,
    claims: str | Path | None = None,
    *,
    holder: str | None = None,
    want: str | None = None,
) -> Claim:
    """Claim an agent identity of a key folder for ``holder``: the one it holds already,
    else ``want``, else the first free slot.

    Parameters
    ----------
    keys : path
        The key folder (``swarm keys init --slots N --out KEYS``); may be read-only.
    claims : path, optional
        The writable folder of the claims (default ``<keys>/claims``), shared by every
        agent that claims from ``keys``.
    holder : str, optional
        The claimant's name, the same across its restarts (default: the host name).
    want : str, optional
        This identity and no other.

    Raises
    ------
    ClaimError
        ``want`` is not a slot, or is held by another holder; no slot is free; the
        claims folder cannot be written. Each in one line naming the holder or folder.
    """
    ids = read_slots(keys)
    who = (holder or socket.gethostname()).strip()
    if not who or "\n" in who:
        raise ClaimError(f"holder {holder!r}: expected a one-line name")
    where = Path(claims) if claims is not None else Path(keys) / "claims"
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ClaimError(f"{where}: cannot make the claims folder: {exc.strerror}") from None
    if want is not None and want not in ids:
        raise ClaimError(f"identity {want!r} is not one of the {len(ids)} slots of {keys}")
    for i, aid in enumerate(ids):  # a restart: the holder's own claim first
        if (where / aid).exists() and _holder_of(where / aid) == who:
            if want is not None and want != aid:
                raise ClaimError(f"holder {who!r} holds {aid} already ({where / aid}), not {want}")
            return Claim(aid, i, len(ids), who, where / aid, kept=True)
    for i, aid in enumerate(ids):
        if want is not None and aid != want:
            continue
        if _take(where / aid, who):
            return Claim(aid, i, len(ids), who, where / aid, kept=False)
        if want is not None:
            raise ClaimError(
                f"identity {aid} is held by {_holder_of(where / aid)!r} ({where / aid}); "
                "one identity flies on one UAV at a time"
            )
    raise ClaimError(
        f"no free identity: all {len(ids)} slots of {keys} are held (claims in {where}); "
        "make more with `swarm keys init --slots N` into a new folder"
    )
