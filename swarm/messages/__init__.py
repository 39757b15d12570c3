"""The wire schema of the swarm bus: every message type, versioned.

Every message is a frozen dataclass with the common header

``src``
    Node id of the publisher (``[A-Za-z0-9_-]``, 1 to 64 characters).
``seq``
    The publisher's sequence number, ``0 <= seq < 2**63``; with ``src`` it
    identifies a message for de-duplication.
``time``
    Publication time, unix seconds (finite, >= 0).
``mission``
    Mission id (same charset as ``src``).

and is carried as one MessagePack map (:func:`encode`, :func:`decode`)::

    {"type": "<tag>", "schema": 1, "src": ..., "seq": ..., "time": ..., "mission": ...,
     <every field of the type>: <value>, ...}

Scalars are MessagePack ints, floats (float64), strings (UTF-8), ``nil`` for an
absent optional value; pairs and string lists are MessagePack arrays; byte
strings are ``bin``; a numpy array is the map
``{"dtype": "<f4", "shape": [T, ny, nx], "data": <bin, C order>}`` with a
little-endian dtype out of :data:`WIRE_DTYPES`.

Decoding trusts nothing: the payload size is checked before unpacking,
unpacking runs with length limits, then the schema version, the type tag, the
field names, every field's type and range, every array's dtype, rank, declared
shape (against the element limit and the data length) and values, and the
cross-field rules (shared dimensions, a symmetric covariance, a chunk's hash).
Every failure raises :class:`DecodeError` with a short :attr:`DecodeError.reason`
out of :data:`DECODE_REASONS`; a receiving process counts and logs it with
:class:`DecodeStats` and keeps running. Building a message with bad values
raises :class:`MessageError` (same reason codes), so what is sent always
decodes.

Error classes::

    SwarmError
    ├── InputError
    │   └── MessageError     a message built (or encoded) with invalid values
    └── DecodeError          a payload rejected by :func:`decode`

Arrays held by a message are read-only views; decoded arrays share the
payload's memory (no copy).

Changing the meaning, name or type of a field, or adding a required one, needs a
new :data:`SCHEMA_VERSION`; ``docs/wire-format.md`` documents version 1.

The package, by job:

- :mod:`swarm.messages.rules`: the validation framework (limits, errors,
  field rules);
- :mod:`swarm.messages.codec`: the :class:`Message` base, :data:`MESSAGE_TYPES`,
  :func:`encode`, :func:`decode` and :class:`DecodeStats`;
- :mod:`swarm.messages.types`: the message types;
- :mod:`swarm.messages.packing`: a large :class:`FloodEstimate` packed into one
  small file for its chunked transfer (:func:`pack_estimate`, :func:`unpack_estimate`).

Every public name is importable from ``swarm.messages``.
"""

from swarm.messages.codec import MESSAGE_TYPES, DecodeStats, Message, decode, encode
from swarm.messages.rules import (
    ACK_KINDS,
    AGENT_MODES,
    COMMAND_ACTIONS,
    DECODE_REASONS,
    ESTIMATE_ENCODINGS,
    EVENT_ID_PATTERN,
    ID_PATTERN,
    LINK_STATES,
    MAX_ARRAY_ELEMENTS,
    MAX_CHUNK_BYTES,
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    WIRE_DTYPES,
    DecodeError,
    MessageError,
    Payload,
    is_valid_id,
)
from swarm.messages.rules import MAX_LIST_LEN as MAX_LIST_LEN
from swarm.messages.rules import MAX_MAP_LEN as MAX_MAP_LEN
from swarm.messages.rules import MAX_RANK as MAX_RANK
from swarm.messages.types import (
    Ack,
    AgentState,
    Chunk,
    DatabaseAnnounce,
    DatabaseChunk,
    DrifterFix,
    DropEvent,
    EstimateAnnounce,
    EstimateChunk,
    FloodEstimate,
    Measurement,
    MissionClock,
    OperatorCommand,
    PlanIntent,
)

__all__ = [
    "ACK_KINDS",
    "AGENT_MODES",
    "COMMAND_ACTIONS",
    "DECODE_REASONS",
    "ESTIMATE_ENCODINGS",
    "EVENT_ID_PATTERN",
    "ID_PATTERN",
    "LINK_STATES",
    "MAX_ARRAY_ELEMENTS",
    "MAX_CHUNK_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "WIRE_DTYPES",
    "Ack",
    "AgentState",
    "Chunk",
    "DatabaseAnnounce",
    "DatabaseChunk",
    "DecodeError",
    "DecodeStats",
    "DrifterFix",
    "DropEvent",
    "EstimateAnnounce",
    "EstimateChunk",
    "FloodEstimate",
    "Measurement",
    "Message",
    "MessageError",
    "MissionClock",
    "OperatorCommand",
    "Payload",
    "PlanIntent",
    "decode",
    "encode",
    "is_valid_id",
]
