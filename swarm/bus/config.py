"""The Zenoh configuration of every swarm node, built in one place.

Every node of the swarm (ground station, agents, world) is a Zenoh **router**
opened in-process (no ``zenohd``): with eclipse-zenoh 1.10 peers never forward
for other peers, while routers relay data around a cut link (G -> B -> A) and
go back to the direct path once it is restored. A node listens on its
``listen`` endpoints and connects to its ``connect`` endpoints; nothing else is
implicit: multicast scouting is off (no surprise links), the default router
endpoint ``tcp/[::]:7447`` is never opened unless listed, and shared memory is
off (between processes of one host it bypasses the network, so link tests
would test nothing).

Settings merge key by key (:meth:`BusConfig.layered`), in increasing
precedence: the defaults of :class:`BusConfig`; a process's own settings file
(an agent's ``[bus]`` table); a bus settings file of the same keys (JSON or
JSON5, ``--bus-config`` or ``$FLOODSWARM_BUS_CONFIG``; ``swarm keys init``
writes one per node with ``tls`` and ``signing``); the environment
(:data:`ENV`: ``FLOODSWARM_LISTEN``, ``FLOODSWARM_CONNECT``); and the command
line (``--listen``, ``--connect``). A later layer replaces the keys it sets and
keeps the others; the maps ``extra``, ``tls`` and ``signing`` merge by their
own keys. :meth:`BusConfig.from_args` is that for every process::

    // bus.json5
    {
      listen: ["tcp/0.0.0.0:7447"],
      connect: ["tcp/10.0.0.2:7447"],
      lease_ms: 1000,            // failover time after a cut link, ms
      keep_alive: 4,             // keep-alive messages per lease
      extra: {"transport/link/rx/max_message_size": 134217728},
    }

Errors::

    InputError
    └── BusConfigError     a bad setting, endpoint or config file (named with
                           the layer it came from); a listen endpoint that
                           cannot be opened (port in use)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any

import json5
import zenoh

from swarm.errors import InputError
from swarm.messages import is_valid_id

__all__ = [
    "DEFAULT_MAX_MESSAGE_BYTES",
    "ENV",
    "PROTOCOLS",
    "BusConfig",
    "BusConfigError",
    "add_bus_arguments",
    "bus_environment",
    "open_session",
    "parse_endpoint",
    "read_bus_file",
    "zenoh_id",
]

#: Link protocols accepted in endpoints.
PROTOCOLS = ("tcp", "udp", "tls", "quic")
#: Protocols of the mission's TLS material: ``quic/`` runs TLS 1.3 inside (it needs ``tls``).
_SECURE = ("tls", "quic")
#: Zenoh's default ``transport/link/rx/max_message_size``, bytes (1 GiB).
DEFAULT_MAX_MESSAGE_BYTES = 1 << 30

_ENDPOINT_RE = re.compile(
    r"(?P<proto>[a-z0-9]+)/"
    r"(?P<host>\[[0-9A-Fa-f:.%a-z0-9]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,251}[A-Za-z0-9])?)"
    r":(?P<port>[0-9]{1,5})"
    r"(?P<rest>[?#]\S*)?"
)
#: Zenoh config paths that :meth:`BusConfig.to_zenoh` owns; ``extra`` cannot set them.
_OWNED = frozenset(
    {
        "id",
        "mode",
        "listen/endpoints",
        "connect/endpoints",
        "scouting/multicast/enabled",
        "transport/link/tx/lease",
        "transport/link/tx/keep_alive",
        "transport/shared_memory/enabled",
    }
)
#: The discovery settings (:attr:`BusConfig.autoconnect`) own these too.
_OWNED_DISCOVERY = frozenset(
    {"scouting/gossip/enabled", "scouting/gossip/autoconnect",
     "scouting/gossip/autoconnect_strategy"}
)  # fmt: skip


#: Environment variables of the bus settings, for what differs per machine: the
#: setting each sets (endpoints separated by commas) or, for the settings file, "file".
#: Unset or empty: not set.
ENV = MappingProxyType(
    {
        "FLOODSWARM_LISTEN": "listen",
        "FLOODSWARM_CONNECT": "connect",
        "FLOODSWARM_BUS_CONFIG": "file",
    }
)
#: Settings that are maps: a later layer merges into them by key instead of replacing them.
_MAPS = ("extra", "tls", "signing")


class BusConfigError(InputError):
    """A bad bus setting, endpoint or config file, or a listen endpoint that cannot be opened.

    ``setting`` names the field at fault when there is one (``"connect"``, ``"lease_ms"``).
    """

    def __init__(self, message: str, *, setting: str | None = None) -> None:
        super().__init__(message)
        self.setting = setting


def parse_endpoint(endpoint: object, *, what: str = "endpoint", listen: bool = False) -> str:
    """Check one Zenoh endpoint, ``<proto>/<host>:<port>[?metadata][#config]``.

    Parameters
    ----------
    endpoint : str
        E.g. ``"tcp/127.0.0.1:7447"``, ``"udp/[::1]:7447"``, ``"tls/ground.local:7447"``,
        ``"quic/ground.local:7447"``.
    what : str
        How the endpoint is named in an error (``"listen endpoint"``, ...).
    listen : bool
        A listen endpoint may use port 0 (the system picks a free port); a
        connect endpoint may not.

    Returns
    -------
    str
        The endpoint, unchanged.

    Raises
    ------
    BusConfigError
        Not a string, a protocol outside :data:`PROTOCOLS`, no host or port,
        a port out of range; the message names the endpoint.
    """
    if not isinstance(endpoint, str):
        raise BusConfigError(f"{what} {endpoint!r}: expected a string like 'tcp/127.0.0.1:7447'")
    m = _ENDPOINT_RE.fullmatch(endpoint)
    if m is None:
        raise BusConfigError(
            f"{what} {endpoint!r}: expected <protocol>/<host>:<port>, e.g. 'tcp/127.0.0.1:7447'"
        )
    if m["proto"] not in PROTOCOLS:
        raise BusConfigError(
            f"{what} {endpoint!r}: protocol {m['proto']!r} is not one of {', '.join(PROTOCOLS)}"
        )
    port = int(m["port"])
    if port > 65535 or (port == 0 and not listen):
        bound = "0 to 65535" if listen else "1 to 65535"
        raise BusConfigError(f"{what} {endpoint!r}: port {port} is not in {bound}")
    return endpoint


def zenoh_id(mission: str, node_id: str, boot: str = "") -> str:
    """The Zenoh session id of a node: a hash of mission, node id and boot nonce.

    A node draws a fresh ``boot`` nonce on every start. With the same id on
    every start, a restarted node's reliable publishers are the same
    sources to zenoh-ext with their sequence numbers back at 0, and
    advanced subscribers silently drop everything up to the old run's last
    number (estimates and acks ignored after a ground restart). Peers learn a
    node's id from its liveliness token (:func:`swarm.bus.keys.alive_key`).

    Parameters
    ----------
    mission, node_id : str
        Ids (:data:`swarm.messages.ID_PATTERN`).
    boot : str
        The start's nonce ("" gives the id peers assume for a node whose token
        carries none).

    Returns
    -------
    str
        1 to 32 lowercase hex digits without leading zeros (Zenoh's rule).

    Raises
    ------
    BusConfigError
        An invalid id.
    """
    for name, value in (("mission", mission), ("node id", node_id)):
        if not is_valid_id(value):
            raise BusConfigError(f"{name} {value!r} is not an id (1 to 64 of A-Z a-z 0-9 _ -)")
    text = f"{mission}/{node_id}" + (f"/{boot}" if boot else "")
    digest = hashlib.blake2b(text.encode(), digest_size=16).hexdigest()
    return digest.lstrip("0") or "1"


@dataclass(frozen=True)
class BusConfig:
    """Settings of one node's Zenoh session (a router).

    Attributes
    ----------
    listen : tuple of str
        Endpoints to listen on, e.g. ``("tcp/0.0.0.0:7447",)``; port 0 lets the
        system pick. Empty: the node only connects out.
    connect : tuple of str
        Endpoints of other routers to connect to (retried in the background
        while they are down).
    mode : str
        Always ``"router"`` (any other value is refused: peers do not relay
        and mixed modes gave duplicates or no relay).
    lease_ms : int
        Transport lease, ms: a silent link is declared dead after this long,
        which is the failover time to a relayed path. 1000 ms measured 1.0 to
        1.1 s outages; 100 ms caused a brief storm of duplicates.
    keep_alive : int
        Keep-alive messages sent per lease (Zenoh's ``keep_alive``).
    multicast_scouting : bool
        Discover routers by UDP multicast (off: links are only those configured).
    shared_memory : bool
        Zenoh shared-memory transport between processes of one host (off: it
        bypasses the links under test).
    extra : mapping of str to JSON value
        Further Zenoh settings, by config path (``"transport/link/rx/max_message_size"``),
        inserted last. The paths set from the fields above cannot be given here.
    tls : mapping or None
        Mutual TLS (``swarm keys init`` writes it): ``{"ca": ..., "cert": ...,
        "key": ...}``, PEM files. Every link is then TLS with client
        certificates required both ways, and every endpoint must be ``tls/`` or ``quic/``
        (QUIC over UDP, with the same certificates: Zenoh's ``transport/link/tls`` keys
        apply to both). A ``quic/`` endpoint without ``tls`` is refused.
        Certificate names are not matched to host names (nodes are reached by
        addresses and aliases the certificates cannot all list): any
        certificate of the mission's CA is accepted at the link, and who may
        write what is decided by the access control (on the common name) and
        the payload signatures.
    signing : mapping or None
        Signed payloads (:mod:`swarm.security.signing`): ``{"key": sign.key,
        "roster": roster.json}``, optionally ``"window_s"`` (default 120).
    autoconnect : bool
        Discovery (docs/bus.md, "Discovery"): open a link to every router whose
        listen locators the links gossip (Zenoh's gossip scouting, router
        autoconnect, strategy ``always``). An agent then needs only the ground's
        endpoint to join the mesh. Off: links are only those configured.
    """

    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    mode: str = "router"
    lease_ms: int = 1000
    keep_alive: int = 4
    multicast_scouting: bool = False
    shared_memory: bool = False
    extra: Mapping[str, Any] = field(default_factory=dict, hash=False)
    tls: Mapping[str, str] | None = field(default=None, hash=False)
    signing: Mapping[str, Any] | None = field(default=None, hash=False)
    # --- discovery (docs/bus.md, "Discovery"), apart from the links' settings above
    autoconnect: bool = False

    def __post_init__(self) -> None:
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise BusConfigError(
                    f"{name}: expected a list of endpoints, got {value!r}", setting=name
                )
            try:
                endpoints = tuple(
                    parse_endpoint(e, what=f"{name} endpoint", listen=name == "listen")
                    for e in value
                )
            except BusConfigError as e:
                raise BusConfigError(str(e), setting=name) from None
            object.__setattr__(self, name, endpoints)
        if self.mode != "router":
            raise BusConfigError(
                f"mode: {self.mode!r} is not supported; every swarm node is a 'router' "
                "(peers do not relay for each other, mixed modes duplicate or lose data)",
                setting="mode",
            )
        for name, lo in (("lease_ms", 1), ("keep_alive", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise BusConfigError(
                    f"{name}: expected an integer >= {lo}, got {value!r}", setting=name
                )
        if self.lease_ms < self.keep_alive:
            raise BusConfigError(
                f"lease_ms: {self.lease_ms} ms is shorter than keep_alive = {self.keep_alive} "
                "messages per lease",
                setting="lease_ms",
            )
        for name in ("multicast_scouting", "shared_memory", "autoconnect"):
            if not isinstance(getattr(self, name), bool):
                raise BusConfigError(
                    f"{name}: expected true or false, got {getattr(self, name)!r}", setting=name
                )
        if not isinstance(self.extra, Mapping):
            raise BusConfigError(
                f"extra: expected a map of config paths, got {self.extra!r}", setting="extra"
            )
        extra: dict[str, Any] = {}
        for path, value in self.extra.items():
            if not isinstance(path, str) or not path or path.strip("/") != path:
                raise BusConfigError(
                    f"extra: {path!r} is not a Zenoh config path like 'a/b/c'", setting="extra"
                )
            if path in _OWNED or path in _OWNED_DISCOVERY:
                raise BusConfigError(
                    f"extra: {path!r} is set by BusConfig itself; use its field", setting="extra"
                )
            try:
                json.dumps(value, allow_nan=False)
            except (TypeError, ValueError) as e:
                raise BusConfigError(
                    f"extra: {path!r}: not a JSON value ({e})", setting="extra"
                ) from None
            extra[path] = value
        object.__setattr__(self, "extra", MappingProxyType(extra))
        endpoints = (*self.listen, *self.connect)
        why = "with tls set every endpoint must be tls/HOST:PORT or quic/HOST:PORT"
        if self.tls is not None:
            object.__setattr__(self, "tls", _files(self.tls, "tls", ("ca", "cert", "key")))
            bad = [e for e in endpoints if e.split("/")[0] not in _SECURE]
        else:
            why = "quic/ needs the mission's certificates (tls: ca, cert, key; swarm keys init)"
            bad = [e for e in endpoints if e.startswith("quic/")]
        if bad:
            where = "listen" if bad[0] in self.listen else "connect"
            raise BusConfigError(f"endpoint {bad[0]!r}: {why}", setting=where)
        if self.signing is not None:
            if not isinstance(self.signing, Mapping):
                raise BusConfigError(
                    f"signing: expected a map of key, roster, got {self.signing!r}",
                    setting="signing",
                )
            sig = dict(self.signing)
            window = sig.pop("window_s", 120.0)
            if isinstance(window, bool) or not isinstance(window, int | float) or not window > 0:
                raise BusConfigError(
                    f"signing.window_s: expected seconds > 0, got {window!r}", setting="signing"
                )
            files = dict(_files(sig, "signing", ("key", "roster")))
            object.__setattr__(self, "signing", MappingProxyType({**files, "window_s": window}))

    @property
    def secure(self) -> bool:
        """Whether links are mutual TLS and payloads signed."""
        return self.tls is not None and self.signing is not None

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_mapping(
        cls, data: Mapping[str, Any], *, source: str = "config", base_dir: Path | None = None
    ) -> BusConfig:
        """A config from a map of the field names (as read from a config file).

        Parameters
        ----------
        data : mapping
            Keys out of the field names of :class:`BusConfig`.
        source : str
            Where ``data`` came from, for the error messages.
        base_dir : Path, optional
            The folder relative file paths of ``tls`` and ``signing`` are in.

        Raises
        ------
        BusConfigError
            An unknown key (named), or a bad value.
        """
        return cls.layered([(source, _layer(data, source, base_dir))])

    @classmethod
    def from_file(cls, path: str | Path) -> BusConfig:
        """Read a JSON or JSON5 config file (comments, unquoted keys, trailing commas).

        Raises
        ------
        BusConfigError
            The file cannot be read or parsed, an unknown key, a bad value.
        """
        return cls.layered([read_bus_file(path)])

    @classmethod
    def layered(cls, layers: Sequence[tuple[str, Mapping[str, Any]]]) -> BusConfig:
        """Merge layers of settings key by key, each over the ones before, and check them.

        Parameters
        ----------
        layers : sequence of (source, mapping)
            Lowest precedence first; ``source`` names the layer in errors (a file, an
            environment variable, a flag). A layer replaces the keys it has and keeps
            the others; the maps ``extra``, ``tls`` and ``signing`` merge by their keys.

        Raises
        ------
        BusConfigError
            An unknown key, or a bad value, named with the layer it came from.
        """
        merged: dict[str, Any] = {}
        origin: dict[str, str] = {}
        for source, data in layers:
            for key, value in _layer(data, source, None).items():
                old = merged.get(key)
                if key in _MAPS and isinstance(old, Mapping) and isinstance(value, Mapping):
                    merged[key] = {**old, **value}
                    origin[key] = f"{origin[key]} + {source}"
                else:
                    merged[key] = value
                    origin[key] = source
        try:
            return cls(**merged)
        except BusConfigError as e:
            where = origin.get(e.setting or "") or " + ".join(s for s, _ in layers) or "defaults"
            raise BusConfigError(f"{where}: {e}", setting=e.setting) from None

    @classmethod
    def from_args(
        cls,
        listen: Sequence[str] | None = None,
        connect: Sequence[str] | None = None,
        config_file: str | Path | None = None,
        *,
        base: Mapping[str, Any] | None = None,
        base_source: str = "settings",
        environ: Mapping[str, str] | None = None,
    ) -> BusConfig:
        """The settings of a process: ``base``, the settings file, the environment, the flags.

        Parameters
        ----------
        listen, connect : sequence of str, optional
            Endpoints from the command line; when given (even empty) they
            replace those of the layers below.
        config_file : path, optional
            A JSON or JSON5 file of the same keys as the fields (``--bus-config``);
            default: ``$FLOODSWARM_BUS_CONFIG``, if set.
        base : mapping, optional
            The process's own bus settings (an agent's ``[bus]`` table), under the file.
        base_source : str
            How ``base`` is named in errors.
        environ : mapping, optional
            The environment (:data:`ENV`); default ``os.environ``, ``{}`` for none.

        Raises
        ------
        BusConfigError
            A bad file, key, value or endpoint, named in the message with its layer.
        """
        env = os.environ if environ is None else environ
        layers: list[tuple[str, Mapping[str, Any]]] = []
        if base:
            layers.append((base_source, base))
        if config_file is not None:
            layers.append(read_bus_file(config_file))
        elif env.get("FLOODSWARM_BUS_CONFIG", "").strip():
            layers.append(read_bus_file(env["FLOODSWARM_BUS_CONFIG"].strip()))
        layers.extend(bus_environment(env))
        if listen is not None:
            layers.append(("--listen", {"listen": listen}))
        if connect is not None:
            layers.append(("--connect", {"connect": connect}))
        return cls.layered(layers)

    # ------------------------------------------------------------------ output

    @property
    def max_message_bytes(self) -> int:
        """Largest message the node accepts, bytes (``transport/link/rx/max_message_size``)."""
        value = self.extra.get("transport/link/rx/max_message_size", DEFAULT_MAX_MESSAGE_BYTES)
        return int(value)

    def to_zenoh(
        self, *, zid: str | None = None, access_control: Mapping[str, Any] | None = None
    ) -> zenoh.Config:
        """The ``zenoh.Config`` of these settings.

        Parameters
        ----------
        zid : str, optional
            Zenoh session id to use (see :func:`zenoh_id`); default: random.
        access_control : mapping, optional
            Zenoh's ``access_control`` section (:func:`swarm.security.access_control`).

        Raises
        ------
        BusConfigError
            Zenoh rejected a value of ``extra`` (the path is named).
        """
        conf = zenoh.Config()
        items: list[tuple[str, Any]] = [
            ("mode", self.mode),
            ("listen/endpoints", list(self.listen)),
            ("connect/endpoints", list(self.connect)),
            ("scouting/multicast/enabled", self.multicast_scouting),
            ("transport/link/tx/lease", self.lease_ms),
            ("transport/link/tx/keep_alive", self.keep_alive),
            ("transport/shared_memory/enabled", self.shared_memory),
        ]
        if zid is not None:
            items.insert(0, ("id", zid))
        if self.tls is not None:
            tls = "transport/link/tls"
            items += [
                (f"{tls}/root_ca_certificate", self.tls["ca"]),
                (f"{tls}/listen_certificate", self.tls["cert"]),
                (f"{tls}/listen_private_key", self.tls["key"]),
                (f"{tls}/connect_certificate", self.tls["cert"]),
                (f"{tls}/connect_private_key", self.tls["key"]),
                (f"{tls}/enable_mtls", True),
                (f"{tls}/verify_name_on_connect", False),
            ]
        if access_control is not None:
            items.append(("access_control", dict(access_control)))
        items += _discovery(self.autoconnect)
        # zenoh.open of a router otherwise waits 500 ms for scouting; readiness is
        # signalled by liveliness tokens instead (``extra`` may set it back).
        items.append(("scouting/delay", 0))
        items.extend(self.extra.items())
        for path, value in items:
            try:
                conf.insert_json5(path, json.dumps(value))
            except zenoh.ZError as e:
                raise BusConfigError(f"zenoh setting {path!r} = {value!r}: {_reason(e)}") from None
        return conf


def _discovery(autoconnect: bool) -> list[tuple[str, Any]]:
    """Zenoh's gossip settings of :attr:`BusConfig.autoconnect` (none when off: Zenoh's
    defaults gossip, and a router connects to nothing it hears of)."""
    if not autoconnect:
        return []
    return [
        ("scouting/gossip/enabled", True),
        ("scouting/gossip/autoconnect", {"router": ["router"], "peer": ["router", "peer"]}),
        ("scouting/gossip/autoconnect_strategy", {"router": {"to_router": "always"}}),
    ]


def _files(section: Mapping[str, Any], name: str, needed: tuple[str, ...]) -> Mapping[str, str]:
    """A section of file paths: exactly ``needed``, each an existing file."""
    if not isinstance(section, Mapping):
        raise BusConfigError(
            f"{name}: expected a map of {', '.join(needed)}, got {section!r}", setting=name
        )
    extra = sorted(set(section) - set(needed))
    missing = [k for k in needed if k not in section]
    if extra or missing:
        raise BusConfigError(
            f"{name}: expected the files {', '.join(needed)}"
            + (f"; unknown {', '.join(extra)}" if extra else "")
            + (f"; missing {', '.join(missing)}" if missing else ""),
            setting=name,
        )
    out: dict[str, str] = {}
    for k in needed:
        v = section[k]
        if not isinstance(v, str | Path) or not Path(v).is_file():
            raise BusConfigError(
                f"{name}.{k}: {v!r} is not a file (run `swarm keys init`)", setting=name
            )
        out[k] = str(Path(v).resolve())
    return MappingProxyType(out)


def open_session(
    config: BusConfig, *, zid: str | None = None, access_control: Mapping[str, Any] | None = None
) -> zenoh.Session:
    """Open a Zenoh session with ``config``.

    Parameters
    ----------
    config : BusConfig
        The settings.
    zid : str, optional
        Zenoh session id (see :func:`zenoh_id`).

    Returns
    -------
    zenoh.Session
        An open session; the caller closes it.

    Raises
    ------
    BusConfigError
        A listen endpoint that cannot be opened (port in use, permission,
        unknown host), in one line naming the endpoint, or any other refusal
        by Zenoh.
    """
    conf = config.to_zenoh(zid=zid, access_control=access_control)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        text = str(e)
        reason = _reason(e)
        failed = [ep for ep in config.listen if _bare(ep) in text]
        if not failed and len(config.listen) == 1:
            failed = list(config.listen)
        if failed:
            raise BusConfigError(f"cannot listen on {', '.join(failed)}: {reason}") from None
        raise BusConfigError(f"cannot open the Zenoh session: {reason}") from None


# ----------------------------------------------------------------------------- helpers


_OS_REASON_RE = re.compile(r"([A-Za-z][A-Za-z ,'-]*?) \(os error \d+\)")
_LOCATION_RE = re.compile(r" at /\S+\.rs:\d+\.?")


def _reason(exc: BaseException) -> str:
    """A one-line reason out of a Zenoh error (the OS error if any, no source locations)."""
    text = str(exc)
    m = _OS_REASON_RE.search(text)
    if m is not None:
        return m.group(1).strip().lower()
    text = _LOCATION_RE.sub("", text).replace("\n", " ").strip()
    return text[:300] or type(exc).__name__


def _bare(endpoint: str) -> str:
    """An endpoint without its metadata and config parts."""
    return re.split(r"[?#]", endpoint, maxsplit=1)[0]


def _layer(data: Any, source: str, base_dir: Path | None) -> dict[str, Any]:
    """One layer of settings: a map of known keys; ``tls`` and ``signing`` file paths made
    relative to ``base_dir`` (the settings file's folder) when given."""
    if not isinstance(data, Mapping):
        raise BusConfigError(f"{source}: expected a map of settings, got {type(data).__name__}")
    known = {f.name for f in fields(BusConfig)}
    for key in data:
        if key not in known:
            raise BusConfigError(
                f"{source}: unknown setting {key!r} (known: {', '.join(sorted(known))})"
            )
    out = dict(data)
    if base_dir is not None:
        for section in ("tls", "signing"):
            sec = out.get(section)
            if isinstance(sec, Mapping):
                out[section] = {
                    k: str(base_dir / v) if isinstance(v, str) and k != "window_s" else v
                    for k, v in sec.items()
                }
    return out


_JSON5_AT_RE = re.compile(r"<string>:(?P<line>\d+) (?P<what>.*) at column (?P<col>\d+)", re.S)


def read_bus_file(path: str | Path) -> tuple[str, dict[str, Any]]:
    """A bus settings file (JSON or JSON5, read by ``json5``) as a layer for
    :meth:`BusConfig.layered`: ``(source, settings)``, file paths made absolute.

    Raises
    ------
    BusConfigError
        The file cannot be read, is not JSON5 (line and column named), repeats a key,
        is not a map, or has an unknown key.
    """
    p = Path(path)
    source = f"bus config {str(p)!r}"
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise BusConfigError(f"{source}: cannot read: {e}") from None
    try:
        data = json5.loads(text, allow_duplicate_keys=False)
    except (ValueError, RecursionError) as e:
        m = _JSON5_AT_RE.fullmatch(str(e))
        why = f"line {m['line']}, column {m['col']}: {m['what']}" if m else str(e)
        why = why.replace("\r", "\\r").replace("\n", "\\n")
        raise BusConfigError(f"{source}: not JSON5: {why}") from None
    return source, _layer(data, source, p.parent)


def bus_environment(environ: Mapping[str, str]) -> list[tuple[str, dict[str, Any]]]:
    """The layers of :data:`ENV`'s endpoint variables that are set (``FLOODSWARM_CONNECT=
    tcp/10.0.0.1:7447,tcp/10.0.0.3:7448``), each named ``$NAME`` for the errors."""
    layers: list[tuple[str, dict[str, Any]]] = []
    for name, setting in ENV.items():
        value = environ.get(name, "").strip()
        if setting != "file" and value:
            endpoints = [e.strip() for e in value.split(",") if e.strip()]
            layers.append((f"${name}", {setting: endpoints}))
    return layers


def add_bus_arguments(
    p: argparse.ArgumentParser, *, listen_example: str = "tcp/0.0.0.0:7447"
) -> None:
    """The bus flags of every process (``ground``, ``world``, ``agent``), one meaning each.

    ``--listen`` and ``--connect`` (repeatable) replace the endpoints of the
    layers below (settings files, ``$FLOODSWARM_LISTEN`` / ``$FLOODSWARM_CONNECT``);
    ``--bus-config`` names a bus settings file (JSON5, the keys of :class:`BusConfig`;
    ``swarm keys init`` writes one per node). Read them back with
    :meth:`BusConfig.from_args` ``(args.listen, args.connect, args.bus_config)``.
    """
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        help=f"endpoint to listen on, e.g. {listen_example} (repeatable; env FLOODSWARM_LISTEN)",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        help="endpoint of a peer (repeatable; env FLOODSWARM_CONNECT)",
    )
    p.add_argument(
        "--bus-config",
        default=None,
        help="bus settings file (JSON5; `swarm keys init` writes one per node), merged key by "
        "key over the process's own settings (env FLOODSWARM_BUS_CONFIG)",
    )
