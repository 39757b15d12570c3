"""The two content hashes of an HDF5 file (a coefficient database, dense or reduced).

``content_sha256`` (root attribute) proves the *contents*: it is the SHA-256 of
a canonical serialisation, independent of HDF5's byte layout (compression,
chunk placement, library version). Every object -- the root group and every
group and dataset below it, in ascending order of absolute path compared as
UTF-8 bytes -- contributes records ``tag + len(payload) (8 bytes, big-endian) +
payload``::

    b"P" path (UTF-8)
    b"G" b""                                     for a group, or, for a dataset:
    b"D" numpy dtype string, little-endian (e.g. "<f4"); "str" for strings
    b"S" canonical JSON of the shape (e.g. "[3,5,4,6]")
    b"B" the data in C order, little-endian (strings: canonical JSON of the list)
    then per attribute, in ascending order of name (UTF-8 bytes), except the
    root's content_sha256 itself:
    b"A" name (UTF-8)
    b"V" canonical JSON of the value

Canonical JSON is ``json.dumps(v, sort_keys=True, separators=(",", ":"),
ensure_ascii=False, allow_nan=True)`` of the value as Python scalars or nested
lists (arrays via ``tolist()``, bytes decoded as UTF-8), so floats are written
in Python's shortest round-trip form and NaN as ``NaN``. An HDF5 object reference
(the dimension scales' ``DIMENSION_LIST`` and ``REFERENCE_LIST``) counts as the
absolute path of the object it points to (``null`` for one no longer linked), so
the hash says which scale is attached to which dimension, not where HDF5 put it.

``data_sha256`` (root attribute) is the SHA-256 of the same records without the
root's ``created`` (and without either hash): two builds of the same numbers,
on any executor or day, have the same ``data_sha256``; their ``content_sha256``
differs by the creation time. The readers check both (:func:`check_hashes`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from swarm.pce.errors import DatabaseError, DatabaseFileError

HASH_ATTR = "content_sha256"
DATA_HASH_ATTR = "data_sha256"
#: root attributes that say when and how a file was made, not what it holds
PROVENANCE_ATTRS = frozenset({HASH_ATTR, DATA_HASH_ATTR, "created"})
#: Errors of h5py / HDF5 on damaged files, turned into DatabaseError when reading.
LOW_LEVEL_ERRORS = (OSError, ValueError, LookupError, TypeError, RuntimeError)


def plain(value: Any) -> Any:
    """An attribute value as JSON-ready Python scalars / nested lists."""
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()] if value.ndim else plain(value.item())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def _resolved(f: h5py.File, value: Any) -> Any:
    """An attribute value with every HDF5 object reference replaced by the absolute path of
    the object it points to (None for one no longer linked): the dimension scales'
    ``DIMENSION_LIST`` and ``REFERENCE_LIST``, hashed as what they attach, not as addresses."""
    if isinstance(value, h5py.Reference):
        return f[value].name if value else None
    if isinstance(value, np.ndarray) and value.dtype.kind in "OV":
        return [_resolved(f, v) for v in value.tolist()]
    if isinstance(value, np.void):
        return [_resolved(f, v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_resolved(f, v) for v in value]
    return value


def _canonical_json(value: Any) -> bytes:
    return json.dumps(
        plain(value), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=True
    ).encode("utf-8")


def _record(h: Any, tag: bytes, payload: bytes | np.ndarray[Any, Any]) -> None:
    """Feed ``tag + len(payload) (8 bytes, big-endian) + payload``; arrays as raw uint8."""
    h.update(tag)
    size = payload.nbytes if isinstance(payload, np.ndarray) else len(payload)
    h.update(size.to_bytes(8, "big"))
    h.update(payload)


class _Tee:
    """Feeds every update to several hashes."""

    def __init__(self, *hashes: Any) -> None:
        self.hashes = hashes

    def update(self, b: Any) -> None:
        for h in self.hashes:
            h.update(b)


@dataclass
class Loaded:
    """Every object of a file: datasets' arrays and every object's attributes."""

    datasets: dict[str, np.ndarray[Any, Any]]
    attrs: dict[str, dict[str, Any]]
    digest: str
    data_digest: str


def _objects(f: h5py.File) -> list[tuple[str, h5py.Group | h5py.Dataset]]:
    found: list[tuple[str, h5py.Group | h5py.Dataset]] = [("/", f)]

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Group | h5py.Dataset):
            found.append(("/" + name, obj))

    f.visititems(visit)
    found.sort(key=lambda t: t[0].encode("utf-8"))
    return found


def load(f: h5py.File, where: str) -> Loaded:
    """Read every object of ``f`` and compute the content hash (module docstring)."""
    h, hd = hashlib.sha256(), hashlib.sha256()  # the content, and the data (docstring)
    both = _Tee(h, hd)
    datasets: dict[str, np.ndarray[Any, Any]] = {}
    attrs: dict[str, dict[str, Any]] = {}
    for path, obj in _objects(f):
        try:
            _record(both, b"P", path.encode("utf-8"))
            if isinstance(obj, h5py.Dataset):
                arr = np.asarray(obj[()])
                datasets[path] = arr
                text = arr.dtype.kind in "OSU"
                dtype = b"str" if text else arr.dtype.newbyteorder("<").str.encode("ascii")
                _record(both, b"D", dtype)
                _record(both, b"S", _canonical_json(list(arr.shape)))
                if text:
                    _record(both, b"B", _canonical_json(arr))
                else:
                    data = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
                    _record(both, b"B", data.reshape(-1).view(np.uint8))
            else:
                _record(both, b"G", b"")
            a: dict[str, Any] = {}
            for name in sorted(obj.attrs.keys(), key=lambda s: s.encode("utf-8")):
                value = obj.attrs[name]
                a[name] = value
                if path == "/" and name == HASH_ATTR:
                    continue
                target = h if path == "/" and name in PROVENANCE_ATTRS else both
                _record(target, b"A", name.encode("utf-8"))
                _record(target, b"V", _canonical_json(_resolved(f, value)))
            attrs[path] = a
        except LOW_LEVEL_ERRORS as exc:
            raise DatabaseError(f"{where}: cannot read {path}: {exc}") from exc
    return Loaded(datasets=datasets, attrs=attrs, digest=h.hexdigest(), data_digest=hd.hexdigest())


def check_hashes(loaded: Loaded, where: str) -> None:
    """DatabaseFileError unless the stored hashes are those of what was read."""
    stored = plain(loaded.attrs["/"].get(HASH_ATTR))
    if not isinstance(stored, str) or not stored:
        raise DatabaseFileError(f"{where}: no {HASH_ATTR} attribute")
    if stored != loaded.digest:
        raise DatabaseFileError(
            f"{where}: content hash mismatch: stored {stored}, computed {loaded.digest}"
        )
    data = plain(loaded.attrs["/"].get(DATA_HASH_ATTR))
    if data is not None and data != loaded.data_digest:
        raise DatabaseFileError(
            f"{where}: data hash mismatch: stored {data}, computed {loaded.data_digest}"
        )
