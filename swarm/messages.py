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
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import re
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar, overload

import msgpack
import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError, SwarmError

__all__ = [
    "ACK_KINDS",
    "AGENT_MODES",
    "COMMAND_ACTIONS",
    "DECODE_REASONS",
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
    "DatabaseAnnounce",
    "DatabaseChunk",
    "DecodeError",
    "DecodeStats",
    "DrifterFix",
    "DropEvent",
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

log = logging.getLogger(__name__)

#: What :func:`decode` takes: the bytes off the bus.
Payload = bytes | bytearray | memoryview

#: Version of the wire schema written by :func:`encode` and required by :func:`decode`.
SCHEMA_VERSION = 1
#: Largest payload :func:`decode` unpacks at all, bytes (each type has its own, smaller
#: or equal limit: ``MAX_BYTES`` of the class).
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
#: Largest number of elements of one array.
MAX_ARRAY_ELEMENTS = 2**25
#: Largest rank of an array on the wire.
MAX_RANK = 8
#: Largest piece of the PCE database in one :class:`DatabaseChunk`, bytes.
MAX_CHUNK_BYTES = 4 * 1024 * 1024
#: Largest MessagePack array (list) and map in a payload.
MAX_LIST_LEN = 4096
MAX_MAP_LEN = 64
#: Node, mission and role ids: the charset of one Zenoh key chunk without wildcards.
ID_PATTERN = r"[A-Za-z0-9_-]{1,64}"
#: Event ids (drops, drifters, measurements), e.g. ``"<agent>-<n>"``: same charset.
EVENT_ID_PATTERN = r"[A-Za-z0-9_-]{1,128}"
#: Flight modes of :attr:`AgentState.mode`.
AGENT_MODES = frozenset(
    {"idle", "takeoff", "transit", "survey", "drop", "measure", "hold", "rtl", "landed"}
)
#: Ground-link states of :attr:`AgentState.link`.
LINK_STATES = frozenset({"direct", "relayed", "lost"})
#: Actions of an :class:`OperatorCommand`: hold where you are, go on, fly home and end.
COMMAND_ACTIONS = frozenset({"hold", "resume", "recall"})
#: Kinds of acknowledged events (:attr:`Ack.kind`).
ACK_KINDS = frozenset({"drop", "measurement"})
#: Reason codes of :class:`DecodeError` and :class:`MessageError`.
DECODE_REASONS = (
    "too_large",  # payload, list, array or dimension over its limit
    "not_msgpack",  # not a (single, complete) MessagePack object
    "schema",  # not a map, or no / another schema version
    "type",  # missing or unknown type tag, or not the expected type
    "field",  # a missing or unknown field, or a field of the wrong type
    "value",  # a value out of range: charset, enum, finiteness, cross-field rule
    "array",  # bad array encoding: dtype, rank, shape, data length, shared dimensions
    "internal",  # a bug of the decoder (never expected; logged with its traceback)
    # signed payloads (swarm.security.signing)
    "unsigned",  # no signature envelope
    "unknown_signer",  # a signer not in the mission's roster
    "bad_signature",  # altered on the way, or forged
    "unauthorized",  # the signer may not write this key, or src is not the signer
    "replayed",  # outside the time window on a key whose messages are always fresh
)

#: The dtypes an array may have on the wire, by their numpy ``dtype.str``.
WIRE_DTYPES: Mapping[str, np.dtype[Any]] = {
    np.dtype(t).newbyteorder("<").str: np.dtype(t).newbyteorder("<")
    for t in (
        "bool",
        "int8",
        "int16",
        "int32",
        "int64",
        "uint8",
        "uint16",
        "uint32",
        "uint64",
        "float32",
        "float64",
    )
}

_ID_RE = re.compile(ID_PATTERN)
_EVENT_ID_RE = re.compile(EVENT_ID_PATTERN)
_SHA_RE = re.compile(r"[0-9a-f]{64}")
_NAME_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_INT64_MAX = 2**63 - 1
_RESERVED = ("type", "schema")


def is_valid_id(value: object) -> bool:
    """Whether ``value`` is a valid node, mission or role id (:data:`ID_PATTERN`)."""
    return isinstance(value, str) and _ID_RE.fullmatch(value) is not None


# ----------------------------------------------------------------------------- errors


class MessageError(InputError):
    """A message built or encoded with an invalid field value.

    Attributes
    ----------
    reason : str
        One of :data:`DECODE_REASONS`.
    field : str or None
        The offending field, if one.
    """

    def __init__(self, reason: str, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.field = field


class DecodeError(SwarmError):
    """A payload rejected by :func:`decode`.

    Attributes
    ----------
    reason : str
        Short code out of :data:`DECODE_REASONS`, for counting.
    field : str or None
        The offending field, if the failure is in one.
    msg_type : str or None
        The payload's type tag, once it is known to be a valid one.
    """

    def __init__(
        self,
        reason: str,
        message: str,
        *,
        field: str | None = None,
        msg_type: str | None = None,
    ) -> None:
        super().__init__(message)
        self.reason = reason
        self.field = field
        self.msg_type = msg_type


class _Invalid(Exception):
    """Internal: a field check failed (turned into MessageError or DecodeError)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


# ----------------------------------------------------------------------------- field rules


class _Rule:
    """How one field is checked, normalised and put on the wire."""

    #: Shape symbols (e.g. ``("k",)``) shared with other fields, or None.
    dims: tuple[int | str, ...] | None = None

    def check(self, value: Any) -> Any:
        """Return the normalised value or raise :class:`_Invalid`."""
        raise NotImplementedError

    def to_wire(self, value: Any) -> Any:
        return value

    def from_wire(self, raw: Any) -> Any:
        return raw

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return None


class _Str(_Rule):
    def __init__(
        self,
        pattern: re.Pattern[str] | None = None,
        *,
        choices: frozenset[str] | None = None,
        max_len: int = 256,
    ) -> None:
        self.pattern = pattern
        self.choices = choices
        self.max_len = max_len

    def check(self, value: Any) -> str:
        if not isinstance(value, str):
            raise _Invalid("field", f"expected a string, got {type(value).__name__}")
        if self.choices is not None:
            if value not in self.choices:
                raise _Invalid("value", f"{_short(value)} is not one of {sorted(self.choices)}")
        elif self.pattern is not None:
            if self.pattern.fullmatch(value) is None:
                raise _Invalid("value", f"{_short(value)} does not match {self.pattern.pattern}")
        elif len(value) > self.max_len:
            raise _Invalid("too_large", f"string of {len(value)} characters > {self.max_len}")
        return str(value)


class _Int(_Rule):
    def __init__(self, lo: int = 0, hi: int = _INT64_MAX) -> None:
        self.lo = lo
        self.hi = hi

    def check(self, value: Any) -> int:
        if type(value) is not int:
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise _Invalid("field", f"expected an integer, got {type(value).__name__}")
            value = int(value)
        if not self.lo <= value <= self.hi:
            raise _Invalid("value", f"{value} is outside [{self.lo}, {self.hi}]")
        return value


class _Float(_Rule):
    def __init__(
        self,
        lo: float = -math.inf,
        hi: float = math.inf,
        *,
        positive: bool = False,
    ) -> None:
        self.lo = lo
        self.hi = hi
        self.positive = positive

    def check(self, value: Any) -> float:
        if type(value) is not float:
            if isinstance(value, bool) or not isinstance(
                value, int | float | np.integer | np.floating
            ):
                raise _Invalid("field", f"expected a number, got {type(value).__name__}")
            value = float(value)
        if not math.isfinite(value):
            raise _Invalid("value", f"{value} is not finite")
        if not self.lo <= value <= self.hi or (self.positive and value <= 0.0):
            bound = "> 0" if self.positive else f"in [{self.lo}, {self.hi}]"
            raise _Invalid("value", f"{value} is not {bound}")
        return value


class _Optional(_Rule):
    def __init__(self, inner: _Rule) -> None:
        self.inner = inner
        self.dims = inner.dims

    def check(self, value: Any) -> Any:
        return None if value is None else self.inner.check(value)

    def to_wire(self, value: Any) -> Any:
        return None if value is None else self.inner.to_wire(value)

    def from_wire(self, raw: Any) -> Any:
        return None if raw is None else self.inner.from_wire(raw)

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return None if value is None else self.inner.shape_of(value)


class _Tuple(_Rule):
    """A fixed-length or bounded sequence of one element rule, held as a tuple."""

    def __init__(
        self,
        item: _Rule,
        *,
        length: int | None = None,
        min_len: int = 0,
        max_len: int = MAX_LIST_LEN,
        dim: str | None = None,
        unique: bool = False,
    ) -> None:
        self.item = item
        self.length = length
        self.min_len = min_len
        self.max_len = max_len
        self.unique = unique
        self.dims = (dim,) if dim is not None else None

    def check(self, value: Any) -> tuple[Any, ...]:
        if not isinstance(value, tuple | list):
            raise _Invalid("field", f"expected a sequence, got {type(value).__name__}")
        n = len(value)
        if self.length is not None and n != self.length:
            raise _Invalid("value", f"expected {self.length} items, got {n}")
        if n > self.max_len:
            raise _Invalid("too_large", f"{n} items > {self.max_len}")
        if n < self.min_len:
            raise _Invalid("value", f"{n} items < {self.min_len}")
        out = []
        for i, v in enumerate(value):
            try:
                out.append(self.item.check(v))
            except _Invalid as e:
                raise _Invalid(e.reason, f"item {i}: {e.detail}") from None
        if self.unique and len(set(out)) != n:
            raise _Invalid("value", "items are not unique")
        return tuple(out)

    def to_wire(self, value: Any) -> Any:
        return list(value)

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return (len(value),)


class _Bytes(_Rule):
    def __init__(self, *, min_len: int = 0, max_len: int) -> None:
        self.min_len = min_len
        self.max_len = max_len

    def check(self, value: Any) -> bytes:
        if not isinstance(value, bytes | bytearray | memoryview):
            raise _Invalid("field", f"expected bytes, got {type(value).__name__}")
        data = bytes(value)
        if len(data) > self.max_len:
            raise _Invalid("too_large", f"{len(data)} bytes > {self.max_len}")
        if len(data) < self.min_len:
            raise _Invalid("value", f"{len(data)} bytes < {self.min_len}")
        return data


def _le(dt: np.dtype[Any]) -> np.dtype[Any]:
    return dt.newbyteorder("<")


class _Array(_Rule):
    """A numpy array of one of ``dtypes`` and shape ``dims`` (ints fixed, strings shared)."""

    def __init__(
        self,
        dtypes: tuple[str, ...],
        dims: tuple[int | str, ...],
        *,
        finite: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> None:
        self.dtypes = tuple(_le(np.dtype(d)) for d in dtypes)
        self.spec = dims
        self.dims = dims
        self.finite = finite
        self.lo = lo
        self.hi = hi

    def check(self, value: Any) -> NDArray[Any]:
        if isinstance(value, np.ndarray):
            arr = value
        elif isinstance(value, list | tuple):
            try:
                arr = np.asarray(value)
            except (TypeError, ValueError) as e:
                raise _Invalid("array", f"not an array: {e}") from None
        else:
            raise _Invalid("array", f"expected an array, got {type(value).__name__}")
        dt = arr.dtype
        if dt.kind not in "biuf":
            raise _Invalid("array", f"dtype {dt} is not numeric")
        if dt.byteorder == ">" or (dt.byteorder == "=" and _le(dt) != dt):
            arr = arr.astype(_le(dt))
        if arr.dtype not in self.dtypes:
            target = self.dtypes[0]
            casting = "same_kind" if target.kind == "f" else "safe"
            if not np.can_cast(arr.dtype, target, casting=casting):  # type: ignore[arg-type]
                raise _Invalid("array", f"dtype {arr.dtype} is not one of {self._names()}")
            arr = arr.astype(target)
        if arr.ndim != len(self.spec):
            raise _Invalid("array", f"rank {arr.ndim}, expected {len(self.spec)} {self._shape()}")
        for n, d in zip(arr.shape, self.spec, strict=True):
            if isinstance(d, int) and n != d:
                raise _Invalid("array", f"shape {arr.shape}, expected {self._shape()}")
        if arr.size > MAX_ARRAY_ELEMENTS:
            raise _Invalid("too_large", f"{arr.size} elements > {MAX_ARRAY_ELEMENTS}")
        if arr.size:
            if self.finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise _Invalid("value", "not all values are finite")
            if self.lo is not None and arr.min() < self.lo:
                raise _Invalid("value", f"values below {self.lo}")
            if self.hi is not None and arr.max() > self.hi:
                raise _Invalid("value", f"values above {self.hi}")
        if arr.flags.writeable or not arr.flags.c_contiguous:
            arr = np.ascontiguousarray(arr).view()
            arr.flags.writeable = False
        return arr

    def _names(self) -> str:
        return "/".join(d.name for d in self.dtypes)

    def _shape(self) -> str:
        return "(" + ", ".join(str(d) for d in self.spec) + ")"

    def to_wire(self, value: Any) -> Any:
        data = memoryview(value.reshape(-1).view(np.uint8)) if value.size else b""
        return {"dtype": value.dtype.str, "shape": list(value.shape), "data": data}

    def from_wire(self, raw: Any) -> Any:
        if not isinstance(raw, dict):
            raise _Invalid("array", f"expected an array map, got {type(raw).__name__}")
        if len(raw) != 3 or set(raw) != {"dtype", "shape", "data"}:
            raise _Invalid("array", "expected exactly the keys dtype, shape, data")
        dtype = WIRE_DTYPES.get(raw["dtype"]) if isinstance(raw["dtype"], str) else None
        if dtype is None:
            raise _Invalid("array", f"dtype {_short(raw['dtype'])} is not allowed")
        if dtype not in self.dtypes:
            raise _Invalid("array", f"dtype {dtype} is not one of {self._names()}")
        shape = raw["shape"]
        if not isinstance(shape, list):
            raise _Invalid("array", "shape is not a list")
        if len(shape) > MAX_RANK:
            raise _Invalid("array", f"rank {len(shape)} > {MAX_RANK}")
        count = 1
        for n in shape:
            if type(n) is not int or n < 0:
                raise _Invalid("array", f"shape {_short(shape)} is not a list of integers >= 0")
            count *= n
            if count > MAX_ARRAY_ELEMENTS or n > MAX_ARRAY_ELEMENTS:
                raise _Invalid("too_large", f"declared shape {_short(shape)} is over the limit")
        data = raw["data"]
        if not isinstance(data, bytes):
            raise _Invalid("array", "data is not bytes")
        if len(data) != count * dtype.itemsize:
            raise _Invalid(
                "array",
                f"{len(data)} data bytes for shape {shape} of {dtype} "
                f"({count * dtype.itemsize} expected)",
            )
        return np.frombuffer(data, dtype=dtype).reshape(shape)

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return tuple(value.shape)


def _short(value: object, n: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


_ID = _Str(_ID_RE)
_EVENT_ID = _Str(_EVENT_ID_RE)
_SHA = _Str(_SHA_RE)
_COUNT = _Int(0, _INT64_MAX)
_STEP = _Int(0, 2**31 - 1)
_CELL = _Tuple(_Int(0, 2**31 - 1), length=2)
_XY = _Float()
_UNIX_S = _Float(0.0)

_HEADER: dict[str, _Rule] = {
    "src": _ID,
    "seq": _Int(0, _INT64_MAX),
    "time": _UNIX_S,
    "mission": _ID,
}


# ----------------------------------------------------------------------------- messages


@dataclass(frozen=True, kw_only=True, eq=False)
class Message:
    """Base of every message: the common header (see the module docstring).

    Attributes
    ----------
    src : str
        Node id of the publisher.
    seq : int
        Publisher's sequence number, ``0 <= seq < 2**63``.
    time : float
        Publication time, unix seconds.
    mission : str
        Mission id.

    Notes
    -----
    Subclasses define ``TAG`` (the wire type tag), ``MAX_BYTES`` (largest
    payload, bytes), ``DIM_MAX`` (limits of shared dimensions) and ``_RULES``
    (one rule per field). Two messages are equal when they are of the same type
    and every field is equal (arrays: same dtype, shape and values).
    """

    TAG: ClassVar[str] = ""
    MAX_BYTES: ClassVar[int] = 4096
    DIM_MAX: ClassVar[Mapping[str, int]] = {}
    _RULES: ClassVar[dict[str, _Rule]] = _HEADER
    _DIMMED: ClassVar[tuple[tuple[str, _Rule], ...]] = ()
    _REQUIRED: ClassVar[frozenset[str]] = frozenset()

    src: str
    seq: int
    time: float
    mission: str

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._RULES = {**_HEADER, **cls.__dict__.get("_FIELDS", {})}

    def __post_init__(self) -> None:
        cls = type(self)
        field_name: str | None = None
        try:
            for name, rule in cls._RULES.items():
                field_name = name
                value = getattr(self, name)
                new = rule.check(value)
                if new is not value:
                    object.__setattr__(self, name, new)
            field_name = None
            self._check_dims()
            self._check()
        except _Invalid as e:
            where = f"{cls.__name__}.{field_name}" if field_name else cls.__name__
            raise MessageError(e.reason, f"{where}: {e.detail}", field=field_name) from None

    def _check_dims(self) -> None:
        bound: dict[str, tuple[int, str]] = {}
        limits = type(self).DIM_MAX
        for name, rule in type(self)._DIMMED:
            shape = rule.shape_of(getattr(self, name))
            if shape is None or rule.dims is None:
                continue
            for n, d in zip(shape, rule.dims, strict=True):
                if not isinstance(d, str):
                    continue
                if d in bound and bound[d][0] != n:
                    other, first = bound[d][1], bound[d][0]
                    raise _Invalid("array", f"{name}: dimension {d} = {n}, but {first} in {other}")
                if d in limits and n > limits[d]:
                    raise _Invalid("too_large", f"{name}: dimension {d} = {n} > {limits[d]}")
                bound[d] = (n, name)

    def _check(self) -> None:
        """Cross-field rules of a type (raise :class:`_Invalid`)."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for name in type(self)._RULES:
            a, b = getattr(self, name), getattr(other, name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (
                    isinstance(a, np.ndarray)
                    and isinstance(b, np.ndarray)
                    and a.dtype == b.dtype
                    and np.array_equal(a, b)
                ):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def to_bytes(self) -> bytes:
        """This message as a wire payload (:func:`encode`)."""
        return encode(self)

    @classmethod
    def from_bytes(cls: type[_M], payload: Payload, *, max_bytes: int | None = None) -> _M:
        """Decode a payload that must hold this type (:func:`decode`)."""
        return decode(payload, cls, max_bytes=max_bytes)


_M = TypeVar("_M", bound=Message)

#: Wire type tag -> message class.
MESSAGE_TYPES: dict[str, type[Message]] = {}


def _register(cls: type[_M]) -> type[_M]:
    names = [f.name for f in dataclasses.fields(cls)]
    if sorted(names) != sorted(cls._RULES) or any(n in _RESERVED for n in names):
        raise AssertionError(f"{cls.__name__}: fields and rules differ")
    if not cls.TAG or cls.TAG in MESSAGE_TYPES:
        raise AssertionError(f"{cls.__name__}: missing or repeated TAG")
    cls._DIMMED = tuple((n, r) for n, r in cls._RULES.items() if r.dims is not None)
    cls._REQUIRED = frozenset(
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    MESSAGE_TYPES[cls.TAG] = cls
    return cls


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class AgentState(Message):
    """Telemetry of one agent, published at 2 Hz or more on ``agent/<id>/state``.

    Attributes
    ----------
    agent : str
        Agent id (the key's ``<id>``).
    x_m, y_m : float
        Position in the mission's local frame (the flood grid's CRS: x east,
        y north), m.
    alt_m : float
        Altitude above the take-off point, m.
    vx_mps, vy_mps : float
        Ground velocity in the local frame, m/s.
    battery : float
        State of charge, fraction in [0, 1].
    mode : str
        Flight mode, one of :data:`AGENT_MODES`.
    link : str
        Ground link as the agent sees it: ``"direct"``, ``"relayed"`` or ``"lost"``.
    estimate_version : int
        Version of the newest :class:`FloodEstimate` the agent holds, 0 for none.
    queue_depth : int
        Events (drops, measurements) not yet acknowledged by the ground.
    plan_step : int
        Planning epoch the agent is executing, >= 0.
    lat_deg, lon_deg : float or None
        WGS 84 position, degrees, when known.
    relay : str or None
        With ``link == "relayed"``: the peer the agent reaches the ground
        through (a peer it holds a direct link to that reports a direct ground
        link), when it knows one.
    command : str or None
        The operator's last command in force (:data:`COMMAND_ACTIONS`), None
        for none.
    """

    TAG: ClassVar[str] = "agent_state"
    MAX_BYTES: ClassVar[int] = 4096
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "agent": _ID,
        "x_m": _XY,
        "y_m": _XY,
        "alt_m": _Float(),
        "vx_mps": _Float(),
        "vy_mps": _Float(),
        "battery": _Float(0.0, 1.0),
        "mode": _Str(choices=AGENT_MODES),
        "link": _Str(choices=LINK_STATES),
        "estimate_version": _COUNT,
        "queue_depth": _COUNT,
        "plan_step": _STEP,
        "lat_deg": _Optional(_Float(-90.0, 90.0)),
        "lon_deg": _Optional(_Float(-180.0, 180.0)),
        "relay": _Optional(_ID),
        "command": _Optional(_Str(choices=COMMAND_ACTIONS)),
    }

    agent: str
    x_m: float
    y_m: float
    alt_m: float
    vx_mps: float
    vy_mps: float
    battery: float
    mode: str
    link: str
    estimate_version: int
    queue_depth: int
    plan_step: int
    lat_deg: float | None = None
    lon_deg: float | None = None
    relay: str | None = None
    command: str | None = None


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class PlanIntent(Message):
    """An agent's intended next drops, on ``agent/<id>/plan``.

    Attributes
    ----------
    agent : str
        Agent id.
    estimate_version : int
        Version of the :class:`FloodEstimate` the plan was made with (0: none).
    first_step : int
        Planning epoch of the first drop.
    cells : ndarray, int (h, 2)
        Grid cells (row, column) of the next ``h`` drops, one per epoch,
        ``h <= 1024``; any integer dtype, values in [0, 2**31).
    drop_times : ndarray, float64 (h,)
        Planned drop times, unix seconds.
    route : ndarray, float32 or float64 (n, 2), or None
        The leg to the first drop as the vehicle flies it: waypoints (x, y)
        in the local frame, m, ``n <= 4096``; None when not known.
    """

    TAG: ClassVar[str] = "plan_intent"
    MAX_BYTES: ClassVar[int] = 128 * 1024
    DIM_MAX: ClassVar[Mapping[str, int]] = {"h": 1024, "n": 4096}
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "agent": _ID,
        "estimate_version": _COUNT,
        "first_step": _STEP,
        "cells": _Array(
            ("int64", "int32", "int16", "int8", "uint32", "uint16", "uint8"),
            ("h", 2),
            lo=0,
            hi=2**31 - 1,
        ),
        "drop_times": _Array(("float64",), ("h",), finite=True, lo=0.0),
        "route": _Optional(_Array(("float32", "float64"), ("n", 2), finite=True)),
    }

    agent: str
    estimate_version: int
    first_step: int
    cells: NDArray[np.integer[Any]]
    drop_times: NDArray[np.float64]
    route: NDArray[np.floating[Any]] | None = None


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class DropEvent(Message):
    """A drifter dropped, on ``agent/<id>/drop``; the ground answers with an :class:`Ack`.

    Attributes
    ----------
    drop_id : str
        Unique id of this drop, e.g. ``"<agent>-<n>"`` (1 to 128 of ``[A-Za-z0-9_-]``).
    drifter_id : str
        Id of the drifter dropped.
    agent : str
        Agent id.
    step : int
        Planning epoch of the drop.
    x_m, y_m : float
        Drop position in the local frame, m.
    cell : (int, int)
        Grid cell (row, column) of the drop.
    dropped_at : float
        Time of the drop, unix seconds.
    """

    TAG: ClassVar[str] = "drop_event"
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "drop_id": _EVENT_ID,
        "drifter_id": _EVENT_ID,
        "agent": _ID,
        "step": _STEP,
        "x_m": _XY,
        "y_m": _XY,
        "cell": _CELL,
        "dropped_at": _UNIX_S,
    }

    drop_id: str
    drifter_id: str
    agent: str
    step: int
    x_m: float
    y_m: float
    cell: tuple[int, int]
    dropped_at: float


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class Measurement(Message):
    """A drifter velocity measurement, on ``agent/<id>/measurement``.

    Attributes
    ----------
    measurement_id : str
        Unique id of this measurement (event-id charset).
    drop_id : str
        The :class:`DropEvent` of the drifter measured.
    drifter_id : str
        Id of the drifter measured.
    agent : str
        Agent id.
    step : int
        Planning epoch of the measurement.
    cell : (int, int)
        Grid cell (row, column) where the drifter was measured.
    x_m, y_m : float
        Drifter position in the local frame, m.
    velocity : (float, float)
        Drifter velocity (vx, vy) in the local frame, m/s.
    error_bound : (float, float)
        Bound of the measurement error on (vx, vy), m/s, both > 0.
    measured_at : float
        Time of the measurement, unix seconds.
    """

    TAG: ClassVar[str] = "measurement"
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "measurement_id": _EVENT_ID,
        "drop_id": _EVENT_ID,
        "drifter_id": _EVENT_ID,
        "agent": _ID,
        "step": _STEP,
        "cell": _CELL,
        "x_m": _XY,
        "y_m": _XY,
        "velocity": _Tuple(_Float(), length=2),
        "error_bound": _Tuple(_Float(positive=True), length=2),
        "measured_at": _UNIX_S,
    }

    measurement_id: str
    drop_id: str
    drifter_id: str
    agent: str
    step: int
    cell: tuple[int, int]
    x_m: float
    y_m: float
    velocity: tuple[float, float]
    error_bound: tuple[float, float]
    measured_at: float


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class Ack(Message):
    """The ground's acknowledgement of events, on ``ground/ack/<agent>``.

    Attributes
    ----------
    agent : str
        The agent whose events are acknowledged.
    kind : str
        ``"drop"`` (:class:`DropEvent` ids) or ``"measurement"``
        (:class:`Measurement` ids).
    ids : tuple of str
        The ids acknowledged, 1 to 1024, unique.
    """

    TAG: ClassVar[str] = "ack"
    MAX_BYTES: ClassVar[int] = 256 * 1024
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "agent": _ID,
        "kind": _Str(choices=ACK_KINDS),
        "ids": _Tuple(_EVENT_ID, min_len=1, max_len=1024, unique=True),
    }

    agent: str
    kind: str
    ids: tuple[str, ...]


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class OperatorCommand(Message):
    """An operator's order to the agents, on ``ground/command`` (from the dashboard).

    Attributes
    ----------
    command_id : str
        Unique id of the command (an agent applies each id once).
    action : str
        One of :data:`COMMAND_ACTIONS`: ``"hold"`` (stop where you are, drop
        nothing until ``"resume"``), ``"resume"`` or ``"recall"`` (fly home and
        end the mission).
    agents : tuple of str
        The agents it is for, 0 to 256 ids; empty: every agent.
    operator : str
        Who gave it, as the dashboard logged it (free text, <= 64 characters).
    """

    TAG: ClassVar[str] = "operator_command"
    MAX_BYTES: ClassVar[int] = 16 * 1024
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "command_id": _EVENT_ID,
        "action": _Str(choices=COMMAND_ACTIONS),
        "agents": _Tuple(_ID, min_len=0, max_len=256, unique=True),
        "operator": _Str(max_len=64),
    }

    command_id: str
    action: str
    agents: tuple[str, ...]
    operator: str


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class FloodEstimate(Message):
    """The ground's flood and parameter estimate, on ``ground/estimate``.

    ``k`` parameters, ``T`` time steps from ``first_step``, a ``(ny, nx)`` grid
    (the PCE database's).

    Attributes
    ----------
    version : int
        Estimate version, >= 1, increasing with every re-estimation.
    database_sha256 : str
        File SHA-256 (64 lowercase hex digits) of the PCE database the
        estimate uses (:class:`DatabaseAnnounce`).
    param_names : tuple of str
        The ``k`` parameter names (database order), unique, ``k <= 256``.
    xi : ndarray, float64 (k,)
        Estimated standardised parameters (the PCE's Gaussian germ).
    cov : ndarray, float64 (k, k)
        Covariance of ``xi``, symmetric.
    lower, upper : ndarray, float64 (k,)
        Set-membership bounds of ``xi``, ``lower <= upper``.
    first_step : int
        Planning epoch of ``depth[0]``.
    depth : ndarray, float32 (T, ny, nx)
        Predicted water depth, m, >= 0.
    velocity : ndarray, float32 (T, ny, nx, 2)
        Predicted depth-averaged velocity (vx, vy), m/s.
    flooded : ndarray, bool or uint8 (T, ny, nx)
        Flooded mask ``f`` (non-zero: flooded).
    n_measurements : int
        Measurements the estimate is based on.
    physical_mean, physical_std : ndarray, float64 (k,), optional
        The estimate in physical units (mean, standard deviation >= 0).
    """

    TAG: ClassVar[str] = "flood_estimate"
    MAX_BYTES: ClassVar[int] = MAX_PAYLOAD_BYTES
    DIM_MAX: ClassVar[Mapping[str, int]] = {"k": 256}
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "version": _Int(1, _INT64_MAX),
        "database_sha256": _SHA,
        "param_names": _Tuple(_Str(_NAME_RE), max_len=256, dim="k", unique=True),
        "xi": _Array(("float64",), ("k",), finite=True),
        "cov": _Array(("float64",), ("k", "k"), finite=True),
        "lower": _Array(("float64",), ("k",), finite=True),
        "upper": _Array(("float64",), ("k",), finite=True),
        "first_step": _STEP,
        "depth": _Array(("float32",), ("T", "ny", "nx"), finite=True, lo=0.0),
        "velocity": _Array(("float32",), ("T", "ny", "nx", 2), finite=True),
        "flooded": _Array(("bool", "uint8"), ("T", "ny", "nx")),
        "n_measurements": _COUNT,
        "physical_mean": _Optional(_Array(("float64",), ("k",), finite=True)),
        "physical_std": _Optional(_Array(("float64",), ("k",), finite=True, lo=0.0)),
    }

    version: int
    database_sha256: str
    param_names: tuple[str, ...]
    xi: NDArray[np.float64]
    cov: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    first_step: int
    depth: NDArray[np.float32]
    velocity: NDArray[np.float32]
    flooded: NDArray[np.bool_ | np.uint8]
    n_measurements: int
    physical_mean: NDArray[np.float64] | None = None
    physical_std: NDArray[np.float64] | None = None

    def _check(self) -> None:
        cov = self.cov
        with np.errstate(all="ignore"):  # an overflow means "not symmetric", not a warning
            symmetric = not cov.size or bool(
                np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * float(np.abs(cov).max()))
            )
        if not symmetric:
            raise _Invalid("value", "cov is not symmetric")
        if np.any(self.lower > self.upper):
            raise _Invalid("value", "lower > upper")


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class MissionClock(Message):
    """The mission's shared time, on ``clock`` (a queryable of the world, or of the ground).

    Mission time ``tau`` (s) at unix time ``t`` is ``(t - epoch) * time_scale``;
    planning step ``s`` starts at ``tau = s * step_s`` and is database step
    ``first_step + s``.

    Attributes
    ----------
    epoch : float
        Unix time of mission time 0 (the start of planning step 0), s.
    time_scale : float
        Mission seconds per wall second, > 0 (1 on a real mission).
    step_s : float
        Planning step, mission s, > 0.
    first_step : int
        Database step of planning step 0.
    steps : int
        Planning steps of the mission, >= 1.
    """

    TAG: ClassVar[str] = "mission_clock"
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "epoch": _UNIX_S,
        "time_scale": _Float(positive=True),
        "step_s": _Float(positive=True),
        "first_step": _STEP,
        "steps": _Int(1, 2**31 - 1),
    }

    epoch: float
    time_scale: float
    step_s: float
    first_step: int
    steps: int


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class DrifterFix(Message):
    """A drifter's track over a read window, from the world's queryable ``world/drifter/<id>/<ms>``.

    The drifter's GPS fixes at both ends of the window ``[t0_s, t1_s]`` give
    the velocity; their bounded errors give ``error_bound``. A query carries
    the :class:`DropEvent` of the drifter, so the answer does not depend on
    whether the world has heard the drop yet.

    Attributes
    ----------
    drifter_id : str
        The drifter.
    t0_s, t1_s : float
        Read window, mission seconds (``t1_s`` is the key's ``<ms>`` / 1000).
    x_m, y_m : float
        Mean position over the window in the local frame, m.
    velocity : (float, float)
        Mean velocity (vx east, vy south) over the window, m/s.
    error_bound : (float, float)
        Bound of the velocity error, m/s, both > 0.
    """

    TAG: ClassVar[str] = "drifter_fix"
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "drifter_id": _EVENT_ID,
        "t0_s": _Float(),
        "t1_s": _Float(),
        "x_m": _XY,
        "y_m": _XY,
        "velocity": _Tuple(_Float(), length=2),
        "error_bound": _Tuple(_Float(positive=True), length=2),
    }

    drifter_id: str
    t0_s: float
    t1_s: float
    x_m: float
    y_m: float
    velocity: tuple[float, float]
    error_bound: tuple[float, float]

    def _check(self) -> None:
        if not self.t0_s < self.t1_s:
            raise _Invalid("value", f"window [{self.t0_s}, {self.t1_s}] is empty")


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class DatabaseAnnounce(Message):
    """The current PCE coefficient database, on ``ground/pce``.

    Its chunks are served on ``ground/pce/<sha256>/<index>``
    (:class:`DatabaseChunk`).

    Attributes
    ----------
    sha256 : str
        SHA-256 of the database file (64 lowercase hex digits).
    size_bytes : int
        File size, bytes, >= 1.
    chunk_size : int
        Bytes per chunk (the last may be shorter), 1 to :data:`MAX_CHUNK_BYTES`.
    n_chunks : int
        ``ceil(size_bytes / chunk_size)``.
    version : int
        Database version, >= 1.
    """

    TAG: ClassVar[str] = "database_announce"
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "sha256": _SHA,
        "size_bytes": _Int(1, _INT64_MAX),
        "chunk_size": _Int(1, MAX_CHUNK_BYTES),
        "n_chunks": _Int(1, _INT64_MAX),
        "version": _Int(1, _INT64_MAX),
    }

    sha256: str
    size_bytes: int
    chunk_size: int
    n_chunks: int
    version: int

    def _check(self) -> None:
        expected = -(-self.size_bytes // self.chunk_size)
        if self.n_chunks != expected:
            raise _Invalid("value", f"n_chunks {self.n_chunks}, expected {expected}")


@_register
@dataclass(frozen=True, kw_only=True, eq=False)
class DatabaseChunk(Message):
    """One piece of the PCE database file, a reply on ``ground/pce/<sha256>/<index>``.

    Attributes
    ----------
    sha256 : str
        SHA-256 of the whole file.
    index : int
        Chunk index, ``0 <= index < n_chunks``.
    n_chunks : int
        Number of chunks of the file.
    data : bytes
        The chunk's bytes, 1 to :data:`MAX_CHUNK_BYTES`.
    chunk_sha256 : str
        SHA-256 of ``data``; checked on construction and decoding
        (:meth:`of` computes it).
    """

    TAG: ClassVar[str] = "database_chunk"
    MAX_BYTES: ClassVar[int] = MAX_CHUNK_BYTES + 4096
    _FIELDS: ClassVar[dict[str, _Rule]] = {
        "sha256": _SHA,
        "index": _Int(0, _INT64_MAX),
        "n_chunks": _Int(1, _INT64_MAX),
        "data": _Bytes(min_len=1, max_len=MAX_CHUNK_BYTES),
        "chunk_sha256": _SHA,
    }

    sha256: str
    index: int
    n_chunks: int
    data: bytes
    chunk_sha256: str

    def _check(self) -> None:
        if self.index >= self.n_chunks:
            raise _Invalid("value", f"index {self.index} >= n_chunks {self.n_chunks}")
        if hashlib.sha256(self.data).hexdigest() != self.chunk_sha256:
            raise _Invalid("value", "chunk_sha256 does not match data")

    @classmethod
    def of(
        cls,
        data: bytes,
        *,
        src: str,
        seq: int,
        time: float,
        mission: str,
        sha256: str,
        index: int,
        n_chunks: int,
    ) -> DatabaseChunk:
        """A chunk with its ``chunk_sha256`` computed from ``data``."""
        return cls(
            src=src,
            seq=seq,
            time=time,
            mission=mission,
            sha256=sha256,
            index=index,
            n_chunks=n_chunks,
            data=data,
            chunk_sha256=hashlib.sha256(data).hexdigest(),
        )


# ----------------------------------------------------------------------------- codec


def encode(msg: Message) -> bytes:
    """Serialise a message to its MessagePack payload.

    Parameters
    ----------
    msg : Message
        Any registered message (already validated on construction).

    Returns
    -------
    bytes
        The payload; :func:`decode` gives back an equal message.

    Raises
    ------
    MessageError
        ``msg`` is not a registered message type (reason ``"type"``), or the
        payload would exceed the type's ``MAX_BYTES`` (``"too_large"``), which
        a receiver would drop.
    """
    cls = type(msg)
    if MESSAGE_TYPES.get(getattr(cls, "TAG", "")) is not cls:
        raise MessageError("type", f"not a message type: {cls.__name__}")
    body: dict[str, Any] = {"type": cls.TAG, "schema": SCHEMA_VERSION}
    for name, rule in cls._RULES.items():
        body[name] = rule.to_wire(getattr(msg, name))
    payload: bytes = msgpack.packb(body, use_bin_type=True)
    if len(payload) > cls.MAX_BYTES:
        raise MessageError(
            "too_large", f"{cls.__name__}: payload of {len(payload)} bytes > {cls.MAX_BYTES}"
        )
    return payload


@overload
def decode(payload: Payload, expected: type[_M], *, max_bytes: int | None = None) -> _M: ...
@overload
def decode(payload: Payload, expected: None = None, *, max_bytes: int | None = None) -> Message: ...
def decode(
    payload: Payload, expected: type[Message] | None = None, *, max_bytes: int | None = None
) -> Message:
    """Parse and validate a payload.

    Parameters
    ----------
    payload : bytes-like
        What came off the bus.
    expected : type, optional
        The message class the key carries; another type is rejected (reason
        ``"type"``).
    max_bytes : int, optional
        Largest payload accepted, bytes. Default: ``expected.MAX_BYTES``, or
        :data:`MAX_PAYLOAD_BYTES` without ``expected``; the type's own
        ``MAX_BYTES`` applies as well.

    Returns
    -------
    Message
        An instance of the payload's type; its arrays are read-only views of
        the payload.

    Raises
    ------
    DecodeError
        For anything wrong, with a :attr:`~DecodeError.reason` out of
        :data:`DECODE_REASONS`; never any other exception.
    """
    try:
        return _decode(payload, expected, max_bytes)
    except DecodeError:
        raise
    except Exception as exc:  # the contract: a bad payload never raises anything else
        log.exception("decoder bug on a payload of %s", type(payload).__name__)
        raise DecodeError("internal", f"decoder failure: {exc!r}") from exc


def _decode(payload: Any, expected: type[Message] | None, max_bytes: int | None) -> Message:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise DecodeError("not_msgpack", f"payload is a {type(payload).__name__}, not bytes")
    limit = (
        max_bytes
        if max_bytes is not None
        else (expected.MAX_BYTES if expected is not None else MAX_PAYLOAD_BYTES)
    )
    limit = min(limit, MAX_PAYLOAD_BYTES)
    if isinstance(payload, memoryview) and (
        payload.ndim != 1 or payload.itemsize != 1 or not payload.c_contiguous
    ):
        raise DecodeError("not_msgpack", "payload is not a flat buffer of bytes")
    size = len(payload)
    if size > limit:
        raise DecodeError("too_large", f"payload of {size} bytes > {limit}")
    try:
        body = msgpack.unpackb(
            payload,
            raw=False,
            use_list=True,
            strict_map_key=True,
            max_str_len=limit,
            max_bin_len=limit,
            max_array_len=MAX_LIST_LEN,
            max_map_len=MAX_MAP_LEN,
            max_ext_len=0,
        )
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as e:
        text = str(e)
        over = "exceeds max_" in text and "max_ext_len" not in text  # ext types: not allowed
        reason = "too_large" if over else "not_msgpack"
        raise DecodeError(
            reason, f"not a MessagePack payload: {text or type(e).__name__}"
        ) from None
    if not isinstance(body, dict):
        raise DecodeError("schema", f"top level is a {type(body).__name__}, not a map")
    version = body.get("schema")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError("schema", f"schema version {_short(version)}, expected {SCHEMA_VERSION}")
    tag = body.get("type")
    cls = MESSAGE_TYPES.get(tag) if isinstance(tag, str) else None
    if cls is None:
        raise DecodeError("type", f"unknown message type {_short(tag)}")
    if expected is not None and cls is not expected:
        raise DecodeError("type", f"got {cls.TAG}, expected {expected.TAG}", msg_type=cls.TAG)
    if size > cls.MAX_BYTES:
        raise DecodeError(
            "too_large", f"{tag}: payload of {size} bytes > {cls.MAX_BYTES}", msg_type=tag
        )
    rules = cls._RULES
    kwargs: dict[str, Any] = {}
    for key, raw in body.items():
        if key in _RESERVED:
            continue
        rule = rules.get(key) if isinstance(key, str) else None
        if rule is None:
            raise DecodeError("field", f"{tag}: unknown field {_short(key)}", msg_type=tag)
        try:
            kwargs[key] = rule.from_wire(raw)
        except _Invalid as e:
            raise DecodeError(
                e.reason, f"{tag}.{key}: {e.detail}", field=key, msg_type=tag
            ) from None
    missing = cls._REQUIRED.difference(kwargs)
    if missing:
        name = sorted(missing)[0]
        raise DecodeError("field", f"{tag}: missing field {name}", field=name, msg_type=tag)
    try:
        return cls(**kwargs)
    except MessageError as e:
        raise DecodeError(e.reason, f"{tag}: {e}", field=e.field, msg_type=tag) from None


# ----------------------------------------------------------------------------- counting


class DecodeStats:
    """Counts of dropped messages per (key, message type, reason); thread-safe.

    Bus callbacks hand payloads to :meth:`decode`, which returns the message
    or, for a bad payload, counts it, logs it and returns None. A warning is
    logged for the 1st, 2nd, 4th, 8th, ... drop of each (key, type, reason),
    so a stream of garbage cannot flood the log.

    Parameters
    ----------
    logger : logging.Logger, optional
        Where drops are logged (default: this module's logger).
    max_keys : int
        Distinct keys counted separately; further keys are counted under
        ``"<other>"`` (a wildcard subscription can see any number of keys).
    """

    OTHER = "<other>"

    def __init__(self, *, logger: logging.Logger | None = None, max_keys: int = 1024) -> None:
        self._log = logger if logger is not None else log
        self._max_keys = max_keys
        self._keys: set[str] = set()
        self._counts: dict[tuple[str, str, str], int] = {}
        self._accepted = 0
        self._lock = threading.Lock()

    @overload
    def decode(
        self,
        payload: Payload,
        expected: type[_M],
        *,
        key: str = "",
        max_bytes: int | None = None,
    ) -> _M | None: ...
    @overload
    def decode(
        self,
        payload: Payload,
        expected: None = None,
        *,
        key: str = "",
        max_bytes: int | None = None,
    ) -> Message | None: ...
    def decode(
        self,
        payload: Payload,
        expected: type[Message] | None = None,
        *,
        key: str = "",
        max_bytes: int | None = None,
    ) -> Message | None:
        """:func:`decode`, returning None (counted, logged) for a bad payload.

        Parameters
        ----------
        payload, expected, max_bytes
            As for :func:`decode`.
        key : str
            The key expression the payload came on (for the counts and the log).
        """
        try:
            msg = decode(payload, expected, max_bytes=max_bytes)
        except DecodeError as e:
            self.record(e, key=key, expected=expected)
            return None
        with self._lock:
            self._accepted += 1
        return msg

    def record(
        self, error: DecodeError, *, key: str = "", expected: type[Message] | None = None
    ) -> None:
        """Count and log one dropped payload."""
        msg_type = error.msg_type or (expected.TAG if expected is not None else "?")
        with self._lock:
            if key not in self._keys:
                if len(self._keys) < self._max_keys:
                    self._keys.add(key)
                else:
                    key = self.OTHER
            entry = (key, msg_type, error.reason)
            n = self._counts.get(entry, 0) + 1
            self._counts[entry] = n
        if n & (n - 1) == 0:
            self._log.warning(
                "dropped a message on %r (%s): %s [%s, %d so far]",
                key,
                msg_type,
                error,
                error.reason,
                n,
            )

    @property
    def accepted(self) -> int:
        """Payloads that decoded."""
        with self._lock:
            return self._accepted

    @property
    def total(self) -> int:
        """Payloads dropped."""
        with self._lock:
            return sum(self._counts.values())

    def count(
        self, *, key: str | None = None, msg_type: str | None = None, reason: str | None = None
    ) -> int:
        """Drops matching every criterion given."""
        with self._lock:
            return sum(
                n
                for (k, t, r), n in self._counts.items()
                if (key is None or k == key)
                and (msg_type is None or t == msg_type)
                and (reason is None or r == reason)
            )

    def snapshot(self) -> dict[str, Any]:
        """The counts as plain data (for a status report or ``metrics.json``).

        Returns
        -------
        dict
            ``{"accepted": int, "dropped": int, "by_reason": {reason: n},
            "entries": [{"key", "type", "reason", "count"}, ...]}``.
        """
        with self._lock:
            items = sorted(self._counts.items())
            accepted = self._accepted
        by_reason: dict[str, int] = {}
        for (_, _, r), n in items:
            by_reason[r] = by_reason.get(r, 0) + n
        return {
            "accepted": accepted,
            "dropped": sum(n for _, n in items),
            "by_reason": by_reason,
            "entries": [{"key": k, "type": t, "reason": r, "count": n} for (k, t, r), n in items],
        }
