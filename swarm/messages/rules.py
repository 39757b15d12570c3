"""The validation framework of the wire schema: limits, errors and field rules.

The schema's constants (limits, id patterns, enumerations, wire dtypes), its
errors (:class:`MessageError` when a message is built, :class:`DecodeError`
when a payload is rejected) and the rules that check, normalise and put on the
wire one field each (:class:`Rule` and its kinds: :class:`Str`, :class:`Int`,
:class:`Float`, :class:`Optional`, :class:`Tuple`, :class:`Bytes`,
:class:`Array`), with the rules shared by many fields (:data:`ID`, ...,
:data:`HEADER`, the common header). A failed check raises :class:`Invalid`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError, SwarmError

__all__ = [
    "ACK_KINDS",
    "AGENT_MODES",
    "CELL",
    "COMMAND_ACTIONS",
    "COUNT",
    "DECODE_REASONS",
    "ESTIMATE_ENCODINGS",
    "EVENT_ID",
    "EVENT_ID_PATTERN",
    "HEADER",
    "ID",
    "ID_PATTERN",
    "INT64_MAX",
    "LINK_STATES",
    "MAX_ARRAY_ELEMENTS",
    "MAX_CHUNK_BYTES",
    "MAX_LIST_LEN",
    "MAX_MAP_LEN",
    "MAX_PAYLOAD_BYTES",
    "MAX_RANK",
    "NAME_RE",
    "SCHEMA_VERSION",
    "SHA",
    "STEP",
    "UNIX_S",
    "WIRE_DTYPES",
    "XY",
    "Array",
    "Bool",
    "Bytes",
    "DecodeError",
    "Float",
    "Int",
    "Invalid",
    "MessageError",
    "Optional",
    "Payload",
    "Rule",
    "Str",
    "Tuple",
    "is_valid_id",
    "short",
]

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
#: How a chunked estimate's file is packed (:attr:`EstimateAnnounce.encoding`,
#: :mod:`swarm.messages.packing`).
ESTIMATE_ENCODINGS = frozenset({"zstd-q1"})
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
    "packing",  # a packed estimate that does not inflate, or not in the packed layout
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
NAME_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")
INT64_MAX = 2**63 - 1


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


class Invalid(Exception):
    """Internal: a field check failed (turned into MessageError or DecodeError)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


# ----------------------------------------------------------------------------- field rules


class Rule:
    """How one field is checked, normalised and put on the wire."""

    #: Shape symbols (e.g. ``("k",)``) shared with other fields, or None.
    dims: tuple[int | str, ...] | None = None

    def check(self, value: Any) -> Any:
        """Return the normalised value or raise :class:`Invalid`."""
        raise NotImplementedError

    def to_wire(self, value: Any) -> Any:
        return value

    def from_wire(self, raw: Any) -> Any:
        return raw

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return None


class Str(Rule):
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
            raise Invalid("field", f"expected a string, got {type(value).__name__}")
        if self.choices is not None:
            if value not in self.choices:
                raise Invalid("value", f"{short(value)} is not one of {sorted(self.choices)}")
        elif self.pattern is not None:
            if self.pattern.fullmatch(value) is None:
                raise Invalid("value", f"{short(value)} does not match {self.pattern.pattern}")
        elif len(value) > self.max_len:
            raise Invalid("too_large", f"string of {len(value)} characters > {self.max_len}")
        return str(value)


class Int(Rule):
    def __init__(self, lo: int = 0, hi: int = INT64_MAX) -> None:
        self.lo = lo
        self.hi = hi

    def check(self, value: Any) -> int:
        if type(value) is not int:
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise Invalid("field", f"expected an integer, got {type(value).__name__}")
            value = int(value)
        if not self.lo <= value <= self.hi:
            raise Invalid("value", f"{value} is outside [{self.lo}, {self.hi}]")
        return value


class Bool(Rule):
    def check(self, value: Any) -> bool:
        if not isinstance(value, bool | np.bool_):
            raise Invalid("field", f"expected true or false, got {type(value).__name__}")
        return bool(value)


class Float(Rule):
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
                raise Invalid("field", f"expected a number, got {type(value).__name__}")
            value = float(value)
        if not math.isfinite(value):
            raise Invalid("value", f"{value} is not finite")
        if not self.lo <= value <= self.hi or (self.positive and value <= 0.0):
            bound = "> 0" if self.positive else f"in [{self.lo}, {self.hi}]"
            raise Invalid("value", f"{value} is not {bound}")
        return value


class Optional(Rule):
    def __init__(self, inner: Rule) -> None:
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


class Tuple(Rule):
    """A fixed-length or bounded sequence of one element rule, held as a tuple."""

    def __init__(
        self,
        item: Rule,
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
            raise Invalid("field", f"expected a sequence, got {type(value).__name__}")
        n = len(value)
        if self.length is not None and n != self.length:
            raise Invalid("value", f"expected {self.length} items, got {n}")
        if n > self.max_len:
            raise Invalid("too_large", f"{n} items > {self.max_len}")
        if n < self.min_len:
            raise Invalid("value", f"{n} items < {self.min_len}")
        out = []
        for i, v in enumerate(value):
            try:
                out.append(self.item.check(v))
            except Invalid as e:
                raise Invalid(e.reason, f"item {i}: {e.detail}") from None
        if self.unique and len(set(out)) != n:
            raise Invalid("value", "items are not unique")
        return tuple(out)

    def to_wire(self, value: Any) -> Any:
        return list(value)

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return (len(value),)


class Bytes(Rule):
    def __init__(self, *, min_len: int = 0, max_len: int) -> None:
        self.min_len = min_len
        self.max_len = max_len

    def check(self, value: Any) -> bytes:
        if not isinstance(value, bytes | bytearray | memoryview):
            raise Invalid("field", f"expected bytes, got {type(value).__name__}")
        data = bytes(value)
        if len(data) > self.max_len:
            raise Invalid("too_large", f"{len(data)} bytes > {self.max_len}")
        if len(data) < self.min_len:
            raise Invalid("value", f"{len(data)} bytes < {self.min_len}")
        return data


def _le(dt: np.dtype[Any]) -> np.dtype[Any]:
    return dt.newbyteorder("<")


class Array(Rule):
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
                raise Invalid("array", f"not an array: {e}") from None
        else:
            raise Invalid("array", f"expected an array, got {type(value).__name__}")
        dt = arr.dtype
        if dt.kind not in "biuf":
            raise Invalid("array", f"dtype {dt} is not numeric")
        if dt.byteorder == ">" or (dt.byteorder == "=" and _le(dt) != dt):
            arr = arr.astype(_le(dt))
        if arr.dtype not in self.dtypes:
            target = self.dtypes[0]
            casting = "same_kind" if target.kind == "f" else "safe"
            if not np.can_cast(arr.dtype, target, casting=casting):  # type: ignore[arg-type]
                raise Invalid("array", f"dtype {arr.dtype} is not one of {self._names()}")
            arr = arr.astype(target)
        if arr.ndim != len(self.spec):
            raise Invalid("array", f"rank {arr.ndim}, expected {len(self.spec)} {self._shape()}")
        for n, d in zip(arr.shape, self.spec, strict=True):
            if isinstance(d, int) and n != d:
                raise Invalid("array", f"shape {arr.shape}, expected {self._shape()}")
        if arr.size > MAX_ARRAY_ELEMENTS:
            raise Invalid("too_large", f"{arr.size} elements > {MAX_ARRAY_ELEMENTS}")
        if arr.size:
            if self.finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise Invalid("value", "not all values are finite")
            if self.lo is not None and arr.min() < self.lo:
                raise Invalid("value", f"values below {self.lo}")
            if self.hi is not None and arr.max() > self.hi:
                raise Invalid("value", f"values above {self.hi}")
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
            raise Invalid("array", f"expected an array map, got {type(raw).__name__}")
        if len(raw) != 3 or set(raw) != {"dtype", "shape", "data"}:
            raise Invalid("array", "expected exactly the keys dtype, shape, data")
        dtype = WIRE_DTYPES.get(raw["dtype"]) if isinstance(raw["dtype"], str) else None
        if dtype is None:
            raise Invalid("array", f"dtype {short(raw['dtype'])} is not allowed")
        if dtype not in self.dtypes:
            raise Invalid("array", f"dtype {dtype} is not one of {self._names()}")
        shape = raw["shape"]
        if not isinstance(shape, list):
            raise Invalid("array", "shape is not a list")
        if len(shape) > MAX_RANK:
            raise Invalid("array", f"rank {len(shape)} > {MAX_RANK}")
        count = 1
        for n in shape:
            if type(n) is not int or n < 0:
                raise Invalid("array", f"shape {short(shape)} is not a list of integers >= 0")
            count *= n
            if count > MAX_ARRAY_ELEMENTS or n > MAX_ARRAY_ELEMENTS:
                raise Invalid("too_large", f"declared shape {short(shape)} is over the limit")
        data = raw["data"]
        if not isinstance(data, bytes):
            raise Invalid("array", "data is not bytes")
        if len(data) != count * dtype.itemsize:
            raise Invalid(
                "array",
                f"{len(data)} data bytes for shape {shape} of {dtype} "
                f"({count * dtype.itemsize} expected)",
            )
        return np.frombuffer(data, dtype=dtype).reshape(shape)

    def shape_of(self, value: Any) -> tuple[int, ...] | None:
        return tuple(value.shape)


def short(value: object, n: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


ID = Str(_ID_RE)
EVENT_ID = Str(_EVENT_ID_RE)
SHA = Str(_SHA_RE)
COUNT = Int(0, INT64_MAX)
STEP = Int(0, 2**31 - 1)
CELL = Tuple(Int(0, 2**31 - 1), length=2)
XY = Float()
UNIX_S = Float(0.0)

HEADER: dict[str, Rule] = {
    "src": ID,
    "seq": Int(0, INT64_MAX),
    "time": UNIX_S,
    "mission": ID,
}
