"""The key space of the swarm bus: every key expression is built and parsed here.

::

    swarm/<mission>/ground/estimate              FloodEstimate      ground -> agents
    swarm/<mission>/ground/estimate/announce     EstimateAnnounce   ground -> agents
    swarm/<mission>/ground/estimate/<sha256>/<index>  EstimateChunk  queryable on the ground
    swarm/<mission>/ground/pce                   DatabaseAnnounce   ground -> agents
    swarm/<mission>/ground/pce/<sha256>/<index>  DatabaseChunk      queryable on the ground
    swarm/<mission>/ground/ack/<agent>           Ack                ground -> one agent
    swarm/<mission>/ground/command               OperatorCommand    ground -> agents
    swarm/<mission>/agent/<id>/state             AgentState         agent -> all (>= 2 Hz)
    swarm/<mission>/agent/<id>/plan              PlanIntent         agent -> all
    swarm/<mission>/agent/<id>/drop              DropEvent          agent -> ground
    swarm/<mission>/agent/<id>/measurement       Measurement        agent -> ground
    swarm/<mission>/alive/<role>/<id>            (liveliness token, no payload)
    swarm/<mission>/clock                        MissionClock       queryable (world or ground)
    swarm/<mission>/world/drifter/<id>/<ms>      DrifterFix         queryable of the world (sim)

A drifter key names the drifter and the end of the read window in mission
milliseconds (``<index>``); its query carries the drifter's :class:`DropEvent`.

``<mission>``, ``<agent>``, ``<id>`` and ``<role>`` are ids of
:data:`swarm.messages.ID_PATTERN` (``[A-Za-z0-9_-]``, 1 to 64 characters), so no
chunk can hold a slash or a Zenoh wildcard or special character
(``*``, ``$``, ``#``, ``?``); ``<sha256>`` is 64 lowercase hex digits and
``<index>`` a decimal integer without leading zeros. Known roles are
:data:`ROLES`; others of the id charset are accepted.

Builders return plain strings (``zenoh.KeyExpr`` takes them as they are);
:func:`parse_key` turns a concrete key back into a :class:`Key` and names the
message type it carries. Selectors with wildcards (for subscribers and
queries) come from the ``*_selector`` functions only.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass
from typing import TypeVar

from swarm.errors import InputError
from swarm.messages import (
    EVENT_ID_PATTERN,
    Ack,
    AgentState,
    DatabaseAnnounce,
    DatabaseChunk,
    DrifterFix,
    DropEvent,
    EstimateAnnounce,
    EstimateChunk,
    FloodEstimate,
    Measurement,
    Message,
    MissionClock,
    OperatorCommand,
    PlanIntent,
    is_valid_id,
)

__all__ = [
    "PREFIX",
    "ROLES",
    "Key",
    "KeyExprError",
    "Topic",
    "ack_key",
    "agent_key",
    "agents_selector",
    "alive_key",
    "alive_selector",
    "chunk_key",
    "chunks_selector",
    "clock_key",
    "command_key",
    "database_key",
    "drifter_key",
    "drifters_selector",
    "drop_key",
    "estimate_announce_key",
    "estimate_chunk_key",
    "estimate_chunks_selector",
    "estimate_key",
    "measurement_key",
    "message_type",
    "mission_selector",
    "parse_key",
    "plan_key",
    "state_key",
]

#: First chunk of every key of the swarm.
PREFIX = "swarm"
#: Roles of liveliness tokens used by the processes.
ROLES = frozenset({"ground", "agent", "world"})

_SHA_RE = re.compile(r"[0-9a-f]{64}")
_EVENT_RE = re.compile(EVENT_ID_PATTERN)
_INDEX_RE = re.compile(r"0|[1-9][0-9]{0,18}")
_ZID_RE = re.compile(r"[1-9a-f][0-9a-f]{0,31}")
_INDEX_MAX = 2**63 - 1
_T = TypeVar("_T")


class KeyExprError(InputError):
    """An id that cannot be a key chunk, or a key outside the swarm's key space."""


class Topic(enum.StrEnum):
    """What a key is for; the value is its path after the mission (with placeholders)."""

    ESTIMATE = "ground/estimate"
    ESTIMATE_ANNOUNCE = "ground/estimate/announce"
    ESTIMATE_CHUNK = "ground/estimate/<sha256>/<index>"
    DATABASE = "ground/pce"
    CHUNK = "ground/pce/<sha256>/<index>"
    ACK = "ground/ack/<agent>"
    COMMAND = "ground/command"
    STATE = "agent/<id>/state"
    PLAN = "agent/<id>/plan"
    DROP = "agent/<id>/drop"
    MEASUREMENT = "agent/<id>/measurement"
    ALIVE = "alive/<role>/<id>"
    CLOCK = "clock"
    DRIFTER = "world/drifter/<id>/<index>"


#: The message type carried on each topic (None: a liveliness token, no payload).
_CARRIES: dict[Topic, type[Message] | None] = {
    Topic.ESTIMATE: FloodEstimate,
    Topic.ESTIMATE_ANNOUNCE: EstimateAnnounce,
    Topic.ESTIMATE_CHUNK: EstimateChunk,
    Topic.DATABASE: DatabaseAnnounce,
    Topic.CHUNK: DatabaseChunk,
    Topic.ACK: Ack,
    Topic.COMMAND: OperatorCommand,
    Topic.STATE: AgentState,
    Topic.PLAN: PlanIntent,
    Topic.DROP: DropEvent,
    Topic.MEASUREMENT: Measurement,
    Topic.ALIVE: None,
    Topic.CLOCK: MissionClock,
    Topic.DRIFTER: DrifterFix,
}
#: The optional parts of :class:`Key` each topic uses.
_PARTS: dict[Topic, frozenset[str]] = {
    Topic.ESTIMATE: frozenset(),
    Topic.ESTIMATE_ANNOUNCE: frozenset(),
    Topic.ESTIMATE_CHUNK: frozenset({"sha256", "index"}),
    Topic.DATABASE: frozenset(),
    Topic.CHUNK: frozenset({"sha256", "index"}),
    Topic.ACK: frozenset({"node"}),
    Topic.COMMAND: frozenset(),
    Topic.STATE: frozenset({"node"}),
    Topic.PLAN: frozenset({"node"}),
    Topic.DROP: frozenset({"node"}),
    Topic.MEASUREMENT: frozenset({"node"}),
    Topic.ALIVE: frozenset({"role", "node", "zid"}),
    Topic.CLOCK: frozenset(),
    Topic.DRIFTER: frozenset({"node", "index"}),
}
_AGENT_TOPICS = {
    "state": Topic.STATE,
    "plan": Topic.PLAN,
    "drop": Topic.DROP,
    "measurement": Topic.MEASUREMENT,
}


def message_type(topic: Topic) -> type[Message] | None:
    """The message class carried on ``topic`` (None for :attr:`Topic.ALIVE`)."""
    return _CARRIES[topic]


def _id(value: object, what: str) -> str:
    if not is_valid_id(value):
        raise KeyExprError(
            f"{what}: {value!r} is not an id (1 to 64 of A-Z a-z 0-9 _ -; no slash or wildcard)"
        )
    assert isinstance(value, str)
    return value


def _event_id(value: object) -> str:
    if not isinstance(value, str) or _EVENT_RE.fullmatch(value) is None:
        raise KeyExprError(f"drifter {value!r} is not an event id (1 to 128 of A-Z a-z 0-9 _ -)")
    return value


def _sha(value: object) -> str:
    if not isinstance(value, str) or _SHA_RE.fullmatch(value) is None:
        raise KeyExprError(f"sha256: {value!r} is not 64 lowercase hex digits")
    return value


def _index(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= _INDEX_MAX:
        raise KeyExprError(f"index: {value!r} is not an integer in [0, 2**63)")
    return value


def _need(value: _T | None, what: str) -> _T:
    if value is None:
        raise KeyExprError(f"{what}: required by this topic")
    return value


def _base(mission: str) -> str:
    return f"{PREFIX}/{_id(mission, 'mission')}"


@dataclass(frozen=True)
class Key:
    """A concrete key of the swarm, parsed (:func:`parse_key`) or to build.

    Attributes
    ----------
    mission : str
        Mission id.
    topic : Topic
        What the key is for.
    node : str or None
        The agent (``agent/<id>/*``, ``ground/ack/<agent>``) or node of a
        liveliness token (``alive/<role>/<id>``); None otherwise.
    role : str or None
        Role of a liveliness token.
    sha256 : str or None
        Database file hash of a chunk key.
    index : int or None
        Chunk index of a chunk key.
    zid : str or None
        Zenoh session id in a liveliness token (optional): how peers map a
        node to its transports, fresh on every start of the node.
    """

    mission: str
    topic: Topic
    node: str | None = None
    role: str | None = None
    sha256: str | None = None
    index: int | None = None
    zid: str | None = None

    def __post_init__(self) -> None:
        used = _PARTS[self.topic]
        for part in ("node", "role", "sha256", "index", "zid"):
            if part not in used and getattr(self, part) is not None:
                raise KeyExprError(f"{part}: not part of a {self.topic.name} key")
        str(self)  # validates every part the topic needs

    def __str__(self) -> str:
        m, t = self.mission, self.topic
        if t is Topic.ESTIMATE:
            return estimate_key(m)
        if t is Topic.ESTIMATE_ANNOUNCE:
            return estimate_announce_key(m)
        if t is Topic.ESTIMATE_CHUNK:
            sha, index = _need(self.sha256, "sha256"), _need(self.index, "index")
            return estimate_chunk_key(m, sha, index)
        if t is Topic.DATABASE:
            return database_key(m)
        if t is Topic.CHUNK:
            return chunk_key(m, _need(self.sha256, "sha256"), _need(self.index, "index"))
        if t is Topic.ACK:
            return ack_key(m, _need(self.node, "node"))
        if t is Topic.ALIVE:
            return alive_key(m, _need(self.role, "role"), _need(self.node, "node"), self.zid)
        if t is Topic.CLOCK:
            return clock_key(m)
        if t is Topic.COMMAND:
            return command_key(m)
        if t is Topic.DRIFTER:
            return drifter_key(m, _need(self.node, "node"), _need(self.index, "index"))
        return agent_key(m, _need(self.node, "node"), t)

    @property
    def message_type(self) -> type[Message] | None:
        """The message class this key carries (None for a liveliness token)."""
        return _CARRIES[self.topic]


# ----------------------------------------------------------------------------- builders


def estimate_key(mission: str) -> str:
    """``swarm/<mission>/ground/estimate``: the flood estimate (:class:`FloodEstimate`)."""
    return f"{_base(mission)}/ground/estimate"


def estimate_announce_key(mission: str) -> str:
    """``swarm/<mission>/ground/estimate/announce``: a chunked estimate (:class:`EstimateAnnounce`)."""
    return f"{_base(mission)}/ground/estimate/announce"


def estimate_chunk_key(mission: str, sha256: str, index: int) -> str:
    """``swarm/<mission>/ground/estimate/<sha256>/<index>``: one :class:`EstimateChunk`."""
    return f"{_base(mission)}/ground/estimate/{_sha(sha256)}/{_index(index)}"


def estimate_chunks_selector(mission: str, sha256: str | None = None) -> str:
    """``swarm/<mission>/ground/estimate/<sha256>/*``: every chunk of a packed estimate
    (``.../estimate/*/*`` without ``sha256``: of every one, the ground's queryable)."""
    return f"{_base(mission)}/ground/estimate/{'*' if sha256 is None else _sha(sha256)}/*"


def command_key(mission: str) -> str:
    """``swarm/<mission>/ground/command``: the operator's commands (:class:`OperatorCommand`)."""
    return f"{_base(mission)}/ground/command"


def database_key(mission: str) -> str:
    """``swarm/<mission>/ground/pce``: the current database (:class:`DatabaseAnnounce`)."""
    return f"{_base(mission)}/ground/pce"


def chunk_key(mission: str, sha256: str, index: int) -> str:
    """``swarm/<mission>/ground/pce/<sha256>/<index>``: one :class:`DatabaseChunk`."""
    return f"{_base(mission)}/ground/pce/{_sha(sha256)}/{_index(index)}"


def chunks_selector(mission: str, sha256: str) -> str:
    """``swarm/<mission>/ground/pce/<sha256>/*``: query every chunk of a database."""
    return f"{_base(mission)}/ground/pce/{_sha(sha256)}/*"


def ack_key(mission: str, agent: str) -> str:
    """``swarm/<mission>/ground/ack/<agent>``: acknowledgements for one agent (:class:`Ack`)."""
    return f"{_base(mission)}/ground/ack/{_id(agent, 'agent')}"


def agent_key(mission: str, agent: str, topic: Topic | str) -> str:
    """``swarm/<mission>/agent/<agent>/<topic>``, topic one of state, plan, drop, measurement.

    Parameters
    ----------
    mission, agent : str
        Ids.
    topic : Topic or str
        :attr:`Topic.STATE`, ... or its last chunk (``"state"``, ...).
    """
    return f"{_base(mission)}/agent/{_id(agent, 'agent')}/{_agent_topic(topic)}"


def _agent_topic(topic: Topic | str) -> str:
    for last, t in _AGENT_TOPICS.items():
        if topic == t or topic == last:
            return last
    raise KeyExprError(f"topic: {topic!r} is not one of {sorted(_AGENT_TOPICS)}")


def state_key(mission: str, agent: str) -> str:
    """``swarm/<mission>/agent/<agent>/state`` (:class:`AgentState`)."""
    return agent_key(mission, agent, Topic.STATE)


def plan_key(mission: str, agent: str) -> str:
    """``swarm/<mission>/agent/<agent>/plan`` (:class:`PlanIntent`)."""
    return agent_key(mission, agent, Topic.PLAN)


def drop_key(mission: str, agent: str) -> str:
    """``swarm/<mission>/agent/<agent>/drop`` (:class:`DropEvent`)."""
    return agent_key(mission, agent, Topic.DROP)


def measurement_key(mission: str, agent: str) -> str:
    """``swarm/<mission>/agent/<agent>/measurement`` (:class:`Measurement`)."""
    return agent_key(mission, agent, Topic.MEASUREMENT)


def agents_selector(mission: str, topic: Topic | str) -> str:
    """``swarm/<mission>/agent/*/<topic>``: subscribe to one topic of every agent."""
    return f"{_base(mission)}/agent/*/{_agent_topic(topic)}"


def alive_key(mission: str, role: str, node: str, zid: str | None = None) -> str:
    """``swarm/<mission>/alive/<role>/<node>[/<zid>]``: a node's liveliness token.

    ``zid`` (the node's Zenoh session id, lowercase hex) lets peers map the
    node to its transports; a node draws a new one on every start.
    """
    key = f"{_base(mission)}/alive/{_id(role, 'role')}/{_id(node, 'node')}"
    return key if zid is None else f"{key}/{_zid(zid)}"


def alive_selector(mission: str, role: str | None = None) -> str:
    """Liveliness of every node (``.../alive/**``) or of one role (``.../alive/<role>/**``)."""
    if role is None:
        return f"{_base(mission)}/alive/**"
    return f"{_base(mission)}/alive/{_id(role, 'role')}/**"


def _zid(value: object) -> str:
    if not isinstance(value, str) or _ZID_RE.fullmatch(value) is None:
        raise KeyExprError(f"zid {value!r} is not a Zenoh id (1 to 32 lowercase hex digits)")
    return value


def clock_key(mission: str) -> str:
    """``swarm/<mission>/clock``: the mission's shared time (:class:`MissionClock`)."""
    return f"{_base(mission)}/clock"


def drifter_key(mission: str, drifter: str, t_ms: int) -> str:
    """``swarm/<mission>/world/drifter/<drifter>/<t_ms>``: a read of a drifter (:class:`DrifterFix`).

    ``t_ms`` is the end of the read window, mission milliseconds.
    """
    return f"{_base(mission)}/world/drifter/{_event_id(drifter)}/{_index(t_ms)}"


def drifters_selector(mission: str) -> str:
    """``swarm/<mission>/world/drifter/**``: the world's queryable of drifter reads."""
    return f"{_base(mission)}/world/drifter/**"


def mission_selector(mission: str) -> str:
    """``swarm/<mission>/**``: every key of a mission."""
    return f"{_base(mission)}/**"


# ----------------------------------------------------------------------------- parser


def parse_key(key: str) -> Key:
    """Parse a concrete key of the swarm's key space.

    Parameters
    ----------
    key : str
        A key as received (``str(sample.key_expr)``), without wildcards.

    Returns
    -------
    Key
        Its parts; ``str(parse_key(k)) == k`` for every valid ``k``.

    Raises
    ------
    KeyExprError
        Not a string, not under ``swarm/``, an unknown path, or an invalid id,
        hash or index (wildcards and empty chunks included).
    """
    if not isinstance(key, str):
        raise KeyExprError(f"key: expected a string, got {type(key).__name__}")
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != PREFIX:
        raise KeyExprError(f"key {key!r} is not under {PREFIX}/<mission>/")
    mission = _id(parts[1], "mission")
    rest = parts[2:]
    head = rest[0]
    if head == "ground":
        if rest == ["ground", "estimate"]:
            return Key(mission, Topic.ESTIMATE)
        if rest == ["ground", "estimate", "announce"]:
            return Key(mission, Topic.ESTIMATE_ANNOUNCE)
        if rest == ["ground", "pce"]:
            return Key(mission, Topic.DATABASE)
        if rest == ["ground", "command"]:
            return Key(mission, Topic.COMMAND)
        if len(rest) == 4 and rest[1] in ("pce", "estimate"):
            if _INDEX_RE.fullmatch(rest[3]) is None:
                raise KeyExprError(f"key {key!r}: chunk index {rest[3]!r} is not a decimal integer")
            topic = Topic.CHUNK if rest[1] == "pce" else Topic.ESTIMATE_CHUNK
            return Key(mission, topic, sha256=_sha(rest[2]), index=_index(int(rest[3])))
        if len(rest) == 3 and rest[1] == "ack":
            return Key(mission, Topic.ACK, node=_id(rest[2], "agent"))
    elif head == "agent":
        if len(rest) == 3 and rest[2] in _AGENT_TOPICS:
            return Key(mission, _AGENT_TOPICS[rest[2]], node=_id(rest[1], "agent"))
    elif rest == ["clock"]:
        return Key(mission, Topic.CLOCK)
    elif head == "world" and len(rest) == 4 and rest[1] == "drifter":
        if _INDEX_RE.fullmatch(rest[3]) is None:
            raise KeyExprError(f"key {key!r}: read time {rest[3]!r} is not a decimal integer")
        return Key(mission, Topic.DRIFTER, node=_event_id(rest[2]), index=_index(int(rest[3])))
    elif head == "alive" and len(rest) in (3, 4):
        zid = _zid(rest[3]) if len(rest) == 4 else None
        return Key(
            mission, Topic.ALIVE, role=_id(rest[1], "role"), node=_id(rest[2], "node"), zid=zid
        )
    raise KeyExprError(f"key {key!r} is not in the swarm's key space")
