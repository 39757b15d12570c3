"""A large :class:`~swarm.messages.FloodEstimate` packed into one small file, and back.

A 200 x 200 estimate with its local surrogate is about 25 MB as one sample
(float32 fields; ``benchmarks/bench_estimate_transfer.py``), mostly numbers that
carry no information at the precision the agents use. :func:`pack_estimate`
makes a file of about 1 MB of it (encoding ``"zstd-q1"``, docs/wire-format.md):

1. **Quantised**: ``depth``, ``velocity``, ``local_jacobian`` and ``local_error``
   become integers on a fixed grid of :data:`QUANTUM` (1 mm, 1 mm/s, 1 mm/s per
   unit of the standardised parameters): an error of at most half a step, 1/40 of
   the model error's floor (20 mm/s, 10 mm). ``local_error`` is rounded up,
   so the surrogate never claims to be better than it is.
2. **Dry cells**: where a step's depth is under ``dry_m`` (1 cm), the step's
   ``velocity`` and ``local_jacobian`` are sent as 0. A planner keeps out of
   cells under the drifters' draft (5 cm; ``swarm.sensing.local.dry_mask``), so
   no plan reads them; ``depth``, ``local_error`` and ``flooded`` stay as they
   are everywhere.
3. **Differenced** along the first (time) axis, split into byte planes (the
   low bytes of every number, then the high bytes) and **compressed** with
   Zstandard (the ``zstandard`` package), level 3.

The other fields (header, parameters, covariance, bounds, ``flooded``) go as
they are on the wire (:func:`~swarm.messages.codec.wire_body`).
:func:`unpack_estimate` inflates at most the announced size and rebuilds the
message through the same checks as :func:`~swarm.messages.decode`; anything
wrong raises :class:`DecodeError` (reason ``"packing"`` for the layout and the
compression, the decoder's reasons for the fields).
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np
import zstandard
from numpy.typing import NDArray

from swarm.messages.codec import from_body, unpack, wire_body
from swarm.messages.rules import (
    MAX_ARRAY_ELEMENTS,
    MAX_PAYLOAD_BYTES,
    MAX_RANK,
    DecodeError,
    MessageError,
)
from swarm.messages.types import FloodEstimate

__all__ = ["DRY_M", "ENCODING", "QUANTUM", "pack_estimate", "unpack_estimate"]

#: The encoding :func:`pack_estimate` writes (:data:`~swarm.messages.ESTIMATE_ENCODINGS`).
ENCODING = "zstd-q1"
#: Step of the integer grid of each quantised field (m, m/s, per unit of xi).
QUANTUM: dict[str, float] = {
    "depth": 1e-3,
    "velocity": 1e-3,
    "local_jacobian": 1e-3,
    "local_error": 1e-3,
}
#: Depth under which a step's velocity and Jacobian are sent as 0, m.
DRY_M = 0.01
_ROUND_UP = frozenset({"local_error"})
_LEVEL = 3
_INT_DTYPES: dict[str, np.dtype[Any]] = {"<i2": np.dtype("<i2"), "<i4": np.dtype("<i4")}
_KEYS = frozenset({"format", "dry_m", "estimate"})


def _bad(detail: str) -> DecodeError:
    return DecodeError("packing", f"packed estimate: {detail}", msg_type=FloodEstimate.TAG)


def _quantise(name: str, a: NDArray[Any]) -> dict[str, Any]:
    step = QUANTUM[name]
    scaled = np.asarray(a, dtype=np.float64) / step
    q = np.ceil(scaled) if name in _ROUND_UP else np.rint(scaled)
    if q.size and float(np.abs(q).max()) >= 2**31 - 1:
        raise MessageError("value", f"{name}: values beyond +-{step * 2**31:g}", field=name)
    diff = np.diff(q.astype(np.int64), axis=0, prepend=0)
    big = bool(diff.size) and int(np.abs(diff).max()) > np.iinfo(np.int16).max
    dt = _INT_DTYPES["<i4" if big else "<i2"]
    flat = diff.astype(dt).reshape(-1).view(np.uint8).reshape(-1, dt.itemsize)
    planes = np.ascontiguousarray(flat.T)
    return {"dtype": dt.str, "shape": list(a.shape), "step": step, "data": planes.tobytes()}


def _dequantise(name: str, raw: Any) -> dict[str, Any]:
    """A quantised field back as the float32 array map of the wire."""
    if not isinstance(raw, dict) or set(raw) != {"dtype", "shape", "step", "data"}:
        raise _bad(f"{name}: expected the keys dtype, shape, step, data")
    dt = _INT_DTYPES.get(raw["dtype"]) if isinstance(raw["dtype"], str) else None
    shape, step, data = raw["shape"], raw["step"], raw["data"]
    if dt is None:
        raise _bad(f"{name}: dtype {raw['dtype']!r} is not <i2 or <i4")
    if not isinstance(shape, list) or not 1 <= len(shape) <= MAX_RANK:
        raise _bad(f"{name}: shape is not a list of 1 to {MAX_RANK} sizes")
    count = 1
    for n in shape:
        if type(n) is not int or n < 0:
            raise _bad(f"{name}: shape {shape!r} is not a list of integers >= 0")
        count *= n
        if count > MAX_ARRAY_ELEMENTS:
            raise DecodeError("too_large", f"packed estimate: {name}: shape {shape} too large")
    if type(step) is not float or not math.isfinite(step) or step <= 0:
        raise _bad(f"{name}: step {step!r} is not a number > 0")
    if not isinstance(data, bytes) or len(data) != count * dt.itemsize:
        raise _bad(
            f"{name}: {len(data) if isinstance(data, bytes) else '?'} data bytes for {shape}"
        )
    planes = np.frombuffer(data, dtype=np.uint8).reshape(dt.itemsize, count)
    diff = np.ascontiguousarray(planes.T).view(dt).reshape(shape)
    values = (np.cumsum(diff, axis=0, dtype=np.int64) * step).astype("<f4")
    return {"dtype": "<f4", "shape": shape, "data": values.tobytes()}


def pack_estimate(est: FloodEstimate, *, dry_m: float = DRY_M) -> tuple[bytes, int]:
    """Pack ``est`` into one file (module docstring).

    Parameters
    ----------
    est : FloodEstimate
    dry_m : float
        Depth under which a step's velocity and Jacobian are sent as 0, m (>= 0;
        0 keeps every cell).

    Returns
    -------
    (bytes, int)
        The file, and the size of what it inflates to (the announcement's
        ``unpacked_bytes``), bytes.

    Raises
    ------
    MessageError
        A bad ``dry_m``, or a field beyond the integer grid (over 2e6 m or m/s).
    """
    if not (math.isfinite(dry_m) and dry_m >= 0):
        raise MessageError("value", f"dry_m: {dry_m} is not >= 0")
    body = wire_body(est)
    dry = np.asarray(est.depth) < dry_m  # (T, ny, nx)
    for name in QUANTUM:
        a = getattr(est, name)
        if a is None:
            body[name] = None
            continue
        if name == "velocity":
            a = np.where(dry[..., None], np.float32(0), a)
        elif name == "local_jacobian":
            a = np.where(dry[: a.shape[0], ..., None, None], np.float32(0), a)
        body[name] = _quantise(name, a)
    raw = msgpack.packb({"format": ENCODING, "dry_m": float(dry_m), "estimate": body},
                        use_bin_type=True)  # fmt: skip
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise MessageError(
            "too_large", f"packed estimate of {len(raw)} bytes > {MAX_PAYLOAD_BYTES}"
        )
    blob = zstandard.ZstdCompressor(level=_LEVEL, write_content_size=True).compress(raw)
    return blob, len(raw)


def unpack_estimate(blob: bytes, *, unpacked_bytes: int) -> FloodEstimate:
    """The estimate of a file made by :func:`pack_estimate`.

    Parameters
    ----------
    blob : bytes
        The file (its hash already checked against the announcement).
    unpacked_bytes : int
        The announced size it inflates to; a frame of another size is refused
        before it is inflated.

    Raises
    ------
    DecodeError
        ``"packing"``: not a Zstandard frame of the announced size, or not the
        layout; else the decoder's reasons for a field.
    """
    limit = min(int(unpacked_bytes), MAX_PAYLOAD_BYTES)
    try:
        size = zstandard.frame_content_size(blob)
        if size != limit:
            raise _bad(f"the frame holds {size} bytes, {unpacked_bytes} announced")
        raw = zstandard.ZstdDecompressor().decompress(blob, max_output_size=limit)
    except zstandard.ZstdError as e:
        raise _bad(f"not a Zstandard frame: {e}") from None
    if len(raw) != limit:  # the frame's own size lied
        raise _bad(f"inflates to {len(raw)} bytes, {limit} announced")
    outer = unpack(raw, limit)
    if not isinstance(outer, dict) or set(outer) != _KEYS or outer["format"] != ENCODING:
        raise _bad(f"not a map of {sorted(_KEYS)} with format {ENCODING!r}")
    body = outer["estimate"]
    if not isinstance(body, dict):
        raise _bad("estimate is not a map")
    for name in QUANTUM:
        if body.get(name) is not None:
            body[name] = _dequantise(name, body[name])
    try:
        msg = from_body(body, FloodEstimate)
    except DecodeError:
        raise
    except Exception as e:  # the contract: a bad file never raises anything else
        raise DecodeError("internal", f"packed estimate: {e!r}") from e
    assert isinstance(msg, FloodEstimate)
    return msg
