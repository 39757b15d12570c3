"""The codec: the :class:`Message` base, the registry of types, encode, decode, counts.

:class:`Message` checks its fields by their rules on construction;
:func:`register` adds a type to :data:`MESSAGE_TYPES`; :func:`encode` and
:func:`decode` put a message on the wire and take it back, trusting nothing;
:class:`DecodeStats` counts and logs the payloads a receiver drops.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar, overload

import msgpack
import numpy as np

from swarm.messages.rules import (
    HEADER,
    MAX_LIST_LEN,
    MAX_MAP_LEN,
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    DecodeError,
    Invalid,
    MessageError,
    Payload,
    Rule,
    short,
)

__all__ = [
    "MESSAGE_TYPES",
    "DecodeStats",
    "Message",
    "decode",
    "encode",
    "from_body",
    "register",
    "unpack",
    "wire_body",
]

log = logging.getLogger(__name__)

_RESERVED = ("type", "schema")


@dataclass(frozen=True, kw_only=True, eq=False)
class Message:
    """Base of every message: the common header (see :mod:`swarm.messages`).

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
    _RULES: ClassVar[dict[str, Rule]] = HEADER
    _DIMMED: ClassVar[tuple[tuple[str, Rule], ...]] = ()
    _REQUIRED: ClassVar[frozenset[str]] = frozenset()

    src: str
    seq: int
    time: float
    mission: str

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._RULES = {**HEADER, **cls.__dict__.get("_FIELDS", {})}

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
        except Invalid as e:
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
                    raise Invalid("array", f"{name}: dimension {d} = {n}, but {first} in {other}")
                if d in limits and n > limits[d]:
                    raise Invalid("too_large", f"{name}: dimension {d} = {n} > {limits[d]}")
                bound[d] = (n, name)

    def _check(self) -> None:
        """Cross-field rules of a type (raise :class:`Invalid`)."""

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


def register(cls: type[_M]) -> type[_M]:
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
    payload: bytes = msgpack.packb(wire_body(msg), use_bin_type=True)
    if len(payload) > cls.MAX_BYTES:
        raise MessageError(
            "too_large", f"{cls.__name__}: payload of {len(payload)} bytes > {cls.MAX_BYTES}"
        )
    return payload


def wire_body(msg: Message) -> dict[str, Any]:
    """The map :func:`encode` packs: the type tag, the schema and every field on the wire.

    Raises
    ------
    MessageError
        ``msg`` is not a registered message type (reason ``"type"``).
    """
    cls = type(msg)
    if MESSAGE_TYPES.get(getattr(cls, "TAG", "")) is not cls:
        raise MessageError("type", f"not a message type: {cls.__name__}")
    body: dict[str, Any] = {"type": cls.TAG, "schema": SCHEMA_VERSION}
    for name, rule in cls._RULES.items():
        body[name] = rule.to_wire(getattr(msg, name))
    return body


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
    return from_body(unpack(payload, limit), expected, size=size)


def unpack(payload: Payload, limit: int) -> Any:
    """Unpack one MessagePack object with :func:`decode`'s limits (strings and bytes of at
    most ``limit`` bytes, lists and maps of at most :data:`MAX_LIST_LEN` and
    :data:`MAX_MAP_LEN` items, no extension types).

    Raises
    ------
    DecodeError
        ``"too_large"`` or ``"not_msgpack"``.
    """
    try:
        return msgpack.unpackb(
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


def from_body(body: Any, expected: type[Message] | None = None, *, size: int = 0) -> Message:
    """The message of an unpacked payload map (what :func:`decode` does after unpacking).

    ``size`` is the payload's size, bytes, checked against the type's limit.

    Raises
    ------
    DecodeError
        As :func:`decode`.
    """
    if not isinstance(body, dict):
        raise DecodeError("schema", f"top level is a {type(body).__name__}, not a map")
    version = body.get("schema")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError("schema", f"schema version {short(version)}, expected {SCHEMA_VERSION}")
    tag = body.get("type")
    cls = MESSAGE_TYPES.get(tag) if isinstance(tag, str) else None
    if cls is None:
        raise DecodeError("type", f"unknown message type {short(tag)}")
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
            raise DecodeError("field", f"{tag}: unknown field {short(key)}", msg_type=tag)
        try:
            kwargs[key] = rule.from_wire(raw)
        except Invalid as e:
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
