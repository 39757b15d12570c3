"""The PCE coefficient database: one HDF5 file per flood scenario.

The ground station fits an expansion of the flow fields of an ensemble and
sends the coefficients to the UAVs, which plan against them (paper, sec. IV.C-D).
HDF5 lets a reader take one time step of one variable without reading the rest
(each step is its own compressed chunk), carries the metadata as attributes,
and is read by hydrology tools.

This module reads and writes the file and splits it for transfer; the object is
:class:`~swarm.pce.coefficients.CoefficientDatabase` and its grid
:class:`~swarm.pce.grid.GridInfo` (both re-exported here).

Layout, schema version 1
------------------------
::

    /                         attrs: format = "floodswarm-pce-coefficients",
                              schema_version = 1, order, members, created (ISO 8601),
                              software_version (swarm.__version__), content_sha256
    /grid                     group; attrs: ny, nx, dx_m, dy_m, crs (str), origin (x, y)
    /times_s                  float64 (T,), seconds since the start of the run
    /params                   group; attrs: names (str[k]), units (str[k]),
                              means (float64[k]), stds (float64[k])  (physical units)
    /pce/indices              int64 (P+1, k), :func:`~swarm.pce.expansion.multi_indices`
    /pce/<var>                group, var in ("vx", "vy", "depth"); vx, vy required;
                              attrs: units; holdout_rel_error, holdout_masked_rel_error
                              (floats, only if a hold-out error was given)
    /pce/<var>/coef           float32 (P+1, T, ny, nx), chunks (P+1, 1, ny, nx),
                              shuffle + gzip level 4 + Fletcher-32 per chunk
    /pce/<var>/holdout_rel_error_per_step           float64 (T,)  (optional)
    /pce/<var>/holdout_masked_rel_error_per_step    float64 (T,)  (optional)
    /pce/<var>/holdout_rms_error                    float32 (T, ny, nx), the variable's
                              units (optional): root-mean-square hold-out error per cell
                              and step, the surrogate's own error where a drifter lands

The CF-1.8 description, for NetCDF readers (xarray with h5netcdf, GDAL, QGIS; the
readers of this module do not need it, and read files without it)::

    /                         attrs: Conventions = "CF-1.8"
    /x, /y                    float64 (nx,), (ny,): cell centres in CRS units, attrs
                              standard_name (projection_x_coordinate, ...), units, axis;
                              HDF5 dimension scales "x" and "y"
    /step                     int64 (T,), 0 .. T-1: dimension scale "step" (of times_s too)
    /crs                      int32 scalar, the grid-mapping variable (absent for a grid
                              without a CRS): grid_mapping_name and its parameters,
                              crs_wkt, spatial_ref, GeoTransform (swarm.pce.cf)
    /pce/term, /pce/parameter int64 (P+1,), (k,): dimension scales of /pce/indices
    /pce/<var>/coef           dimensions (term, step, y, x); attrs units, long_name,
                              grid_mapping = "/crs"; holdout_rms_error (step, y, x) alike,
                              the per-step hold-out errors (step)

Grid: cell ``(i, j)`` (row, column) of a ``(ny, nx)`` field has its centre at
``x = origin[0] + (j + 0.5) * dx_m``, ``y = origin[1] + (i + 0.5) * dy_m`` in
``crs`` units (metres for a projected CRS); ``dy_m`` is negative when row 0 is
the north edge (GeoTIFF convention), so ``origin`` is always the outer corner
of cell (0, 0).

Coefficients are stored as float32: its relative rounding (6e-8) is far below
any hold-out error of the expansion, and it halves the bytes sent to the UAVs.
:class:`CoefficientDatabase` rounds to float32 on construction, so an object
written and read back compares equal, field by field.

Two hashes
----------
``content_sha256`` and ``data_sha256`` (root attributes) prove the contents,
whatever HDF5's byte layout; the second leaves out the creation time, so two
builds of the same numbers share it (:mod:`swarm.pce.h5hash` defines both).
:func:`read_database` checks both.

The *file* hash of :func:`file_sha256` is the SHA-256 of the raw file bytes. It
protects a transfer: :func:`database_bytes_chunks` splits the file for the
network and :func:`assemble_chunks` checks the reassembled bytes against it;
:func:`read_database` then checks the content hash.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from swarm.errors import InputError
from swarm.pce.cf import GRID_MAPPING, cell_centres, coordinate_attrs, grid_mapping_attrs
from swarm.pce.coefficients import (
    COEF_DTYPE,
    REQUIRED_VARIABLES,
    VARIABLE_UNITS,
    VARIABLES,
    CoefficientDatabase,
)
from swarm.pce.errors import DatabaseError, DatabaseFileError
from swarm.pce.expansion import HoldoutError
from swarm.pce.grid import GridInfo
from swarm.pce.h5hash import (
    DATA_HASH_ATTR,
    HASH_ATTR,
    LOW_LEVEL_ERRORS,
    Loaded,
    check_hashes,
    load,
    plain,
)
from swarm.pce.sampling import Prior

__all__ = [
    "COEF_DTYPE",
    "FORMAT",
    "REQUIRED_VARIABLES",
    "SCHEMA_VERSION",
    "VARIABLES",
    "VARIABLE_UNITS",
    "CoefficientDatabase",
    "GridInfo",
    "assemble_chunks",
    "database_bytes_chunks",
    "database_data_sha256",
    "file_sha256",
    "read_coefficient_step",
    "read_database",
    "verify_database",
    "write_database",
]

#: Schema version written, and the only one read.
SCHEMA_VERSION = 1
#: Value of the root ``format`` attribute.
FORMAT = "floodswarm-pce-coefficients"

_GZIP_LEVEL = 4
_READ_BLOCK = 1 << 20


# ----------------------------------------------------------------------------- writing


def _str_array(values: Iterable[str]) -> np.ndarray[Any, Any]:
    return np.array(list(values), dtype=h5py.string_dtype("utf-8"))


def _write_header(f: h5py.File, fmt: str, db: Any) -> None:
    """The root attributes, grid, times and parameters (a dense or a reduced database)."""
    f.attrs["format"] = fmt
    f.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
    f.attrs["order"] = np.int64(db.order)
    f.attrs["members"] = np.int64(db.members)
    f.attrs["created"] = db.created
    f.attrs["software_version"] = db.software_version
    g = f.create_group("grid")
    g.attrs["ny"] = np.int64(db.grid.ny)
    g.attrs["nx"] = np.int64(db.grid.nx)
    g.attrs["dx_m"] = np.float64(db.grid.dx_m)
    g.attrs["dy_m"] = np.float64(db.grid.dy_m)
    g.attrs["crs"] = db.grid.crs
    g.attrs["origin"] = np.array(db.grid.origin, dtype=np.float64)
    t = f.create_dataset("times_s", data=db.times_s)
    t.attrs["units"] = "s"
    p = f.create_group("params")
    p.attrs["names"] = _str_array(q.name for q in db.priors)
    p.attrs["units"] = _str_array(q.unit for q in db.priors)
    p.attrs["means"] = np.array([q.mean for q in db.priors], dtype=np.float64)
    p.attrs["stds"] = np.array([q.std for q in db.priors], dtype=np.float64)


def _write_holdout(vg: h5py.Group, ho: HoldoutError | None) -> None:
    if ho is not None:
        vg.attrs["holdout_rel_error"] = np.float64(ho.overall)
        vg.create_dataset("holdout_rel_error_per_step", data=ho.per_step)
        if ho.masked_overall is not None and ho.masked_per_step is not None:
            vg.attrs["holdout_masked_rel_error"] = np.float64(ho.masked_overall)
            vg.create_dataset("holdout_masked_rel_error_per_step", data=ho.masked_per_step)


def _write(f: h5py.File, db: CoefficientDatabase) -> None:
    _write_header(f, FORMAT, db)
    pce = f.create_group("pce")
    pce.create_dataset("indices", data=db.indices)
    p1 = db.indices.shape[0]
    for var, c in db.coef.items():
        vg = pce.create_group(var)
        vg.attrs["units"] = VARIABLE_UNITS[var]
        vg.create_dataset(
            "coef",
            data=c,
            chunks=(p1, 1, db.grid.ny, db.grid.nx),
            compression="gzip",
            compression_opts=_GZIP_LEVEL,
            shuffle=True,
            fletcher32=True,
        )
        _write_holdout(vg, db.holdout.get(var))
        em = db.error_maps.get(var)
        if em is not None:
            vg.create_dataset(
                "holdout_rms_error",
                data=em,
                chunks=(1, db.grid.ny, db.grid.nx),
                compression="gzip",
                compression_opts=_GZIP_LEVEL,
                shuffle=True,
                fletcher32=True,
            )


def _write_cf(f: h5py.File, db: CoefficientDatabase) -> None:
    """The CF-1.8 description (module docstring): coordinates, dimension scales, grid mapping."""
    f.attrs["Conventions"] = "CF-1.8"
    xs, ys = cell_centres(db.grid)
    x_attrs, y_attrs = coordinate_attrs(db.grid)
    mapping = grid_mapping_attrs(db.grid)
    x = f.create_dataset("x", data=xs)
    x.attrs.update(x_attrs)
    y = f.create_dataset("y", data=ys)
    y.attrs.update(y_attrs)
    step = f.create_dataset("step", data=np.arange(db.times_s.size, dtype=np.int64))
    step.attrs["long_name"] = "time step index (times_s: its time since the start of the run)"
    pce = f["pce"]
    term = pce.create_dataset("term", data=np.arange(db.indices.shape[0], dtype=np.int64))
    term.attrs["long_name"] = "index of the Hermite polynomial (a row of /pce/indices)"
    param = pce.create_dataset("parameter", data=np.arange(len(db.priors), dtype=np.int64))
    param.attrs["long_name"] = "index of the parameter (/params names)"
    for scale, name in ((x, "x"), (y, "y"), (step, "step"), (term, "term"), (param, "parameter")):
        scale.make_scale(name)
    f["times_s"].attrs["long_name"] = "time since the start of the flood run"
    f["times_s"].dims[0].attach_scale(step)
    pce["indices"].dims[0].attach_scale(term)
    pce["indices"].dims[1].attach_scale(param)
    if mapping is not None:
        crs = f.create_dataset(GRID_MAPPING, data=np.int32(0))
        crs.attrs.update(mapping)
    for var in db.coef:
        vg = pce[var]
        fields: list[tuple[Any, tuple[Any, ...], str]] = [
            (vg["coef"], (term, step, y, x), "Hermite PCE coefficients")
        ]
        if "holdout_rms_error" in vg:
            fields.append((vg["holdout_rms_error"], (step, y, x), "RMS hold-out error"))
        for d, scales, what in fields:
            for dim, scale in zip(d.dims, scales, strict=True):
                dim.attach_scale(scale)
            d.attrs["long_name"] = f"{what} of {var}"
            d.attrs["units"] = VARIABLE_UNITS[var]
            if mapping is not None:
                d.attrs["grid_mapping"] = "/" + GRID_MAPPING
        for name in ("holdout_rel_error_per_step", "holdout_masked_rel_error_per_step"):
            if name in vg:
                vg[name].dims[0].attach_scale(step)


def _fsync(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_database(path: str | os.PathLike[str], db: CoefficientDatabase) -> str:
    """Write ``db`` to one HDF5 file, atomically.

    The file is written to a temporary file next to ``path``, its content hash
    is computed from what was written and stored as the root attribute
    ``content_sha256``, and it is moved over ``path`` with :func:`os.replace`:
    a reader sees the old file or the complete new one, never a partial one.

    Parameters
    ----------
    path : path-like
        Destination; its directory must exist.
    db : CoefficientDatabase
        Its ``content_sha256`` field is ignored.

    Returns
    -------
    str
        The content hash written (64 hex digits).
    """
    if not isinstance(db, CoefficientDatabase):
        raise InputError(f"db: expected CoefficientDatabase, got {type(db).__name__}")

    def write(f: h5py.File) -> None:
        _write(f, db)
        _write_cf(f, db)

    return _write_atomic(path, write)


def _write_atomic(path: str | os.PathLike[str], write: Callable[[h5py.File], None]) -> str:
    """``write`` into a temporary file, hash it (data, then content), move it over ``path``."""
    dest = Path(path)
    if not dest.parent.is_dir():
        raise InputError(f"path: directory {str(dest.parent)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            write(f)
        with h5py.File(tmp, "r+") as f:
            f.attrs[DATA_HASH_ATTR] = load(f, tmp).data_digest
            digest = load(f, tmp).digest
            f.attrs[HASH_ATTR] = digest
        _fsync(tmp)
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return digest


# ----------------------------------------------------------------------------- reading


@contextmanager
def _reading(path: str | os.PathLike[str]) -> Iterator[tuple[h5py.File, str]]:
    """Open a database for reading; any low-level read failure becomes a DatabaseError."""
    where = os.fspath(path)
    if not Path(where).is_file():
        raise DatabaseFileError(f"{where}: no such file")
    if not h5py.is_hdf5(where):
        raise DatabaseFileError(f"{where}: not an HDF5 file")
    try:
        f = h5py.File(where, "r")
    except OSError as exc:
        raise DatabaseFileError(f"{where}: cannot open as HDF5: {exc}") from exc
    try:
        with f:
            yield f, where
    except (InputError, DatabaseFileError):
        raise
    except DatabaseError as exc:  # what the readers found wrong in the file: a bad file
        raise DatabaseFileError(str(exc)) from exc.__cause__
    except LOW_LEVEL_ERRORS as exc:
        raise DatabaseFileError(
            f"{where}: unreadable contents: {type(exc).__name__}: {exc}"
        ) from exc


def _check_schema(f: h5py.File, where: str, expected: str = FORMAT) -> None:
    fmt = plain(f.attrs.get("format"))
    if fmt != expected:
        raise DatabaseError(
            f"{where}: not a coefficient database (format {fmt!r}, expected {expected!r})"
        )
    version = plain(f.attrs.get("schema_version"))
    if version != SCHEMA_VERSION:
        raise DatabaseError(
            f"{where}: schema version {version!r}; this reader supports {SCHEMA_VERSION}"
        )


class _Parts:
    """Typed access to a loaded file's datasets and attributes (DatabaseError when missing)."""

    def __init__(self, loaded: Loaded, where: str) -> None:
        self.ds, self.at, self.where = loaded.datasets, loaded.attrs, where

    def dataset(self, path: str) -> np.ndarray[Any, Any]:
        if path not in self.ds:
            raise DatabaseError(f"{self.where}: missing dataset {path}")
        return self.ds[path]

    def attr(self, obj: str, name: str) -> Any:
        if obj not in self.at:
            raise DatabaseError(f"{self.where}: missing group {obj}")
        if name not in self.at[obj]:
            raise DatabaseError(f"{self.where}: missing attribute {name!r} of {obj}")
        return plain(self.at[obj][name])

    def header(self) -> tuple[GridInfo, tuple[Prior, ...]]:
        """The grid and the priors (:func:`_write_header`)."""
        attr = self.attr
        grid = GridInfo(
            ny=attr("/grid", "ny"),
            nx=attr("/grid", "nx"),
            dx_m=attr("/grid", "dx_m"),
            dy_m=attr("/grid", "dy_m"),
            crs=attr("/grid", "crs"),
            origin=tuple(attr("/grid", "origin")),
        )
        names, units = attr("/params", "names"), attr("/params", "units")
        means, stds = attr("/params", "means"), attr("/params", "stds")
        if not (len(names) == len(units) == len(means) == len(stds)):
            raise DatabaseError(f"{self.where}: /params names, units, means, stds differ in length")
        priors = tuple(
            Prior(name=n, mean=m, std=s, unit=u)
            for n, m, s, u in zip(names, means, stds, units, strict=True)
        )
        return grid, priors

    def holdout(self, group: str) -> HoldoutError | None:
        """The hold-out error of a variable's group (:func:`_write_holdout`), if it has one."""
        if "holdout_rel_error" not in self.at[group]:
            return None
        masked = "holdout_masked_rel_error" in self.at[group]
        return HoldoutError(
            overall=self.attr(group, "holdout_rel_error"),
            per_step=self.dataset(f"{group}/holdout_rel_error_per_step"),
            masked_overall=self.attr(group, "holdout_masked_rel_error") if masked else None,
            masked_per_step=(
                self.dataset(f"{group}/holdout_masked_rel_error_per_step") if masked else None
            ),
        )

    def hashes(self) -> tuple[str, str]:
        """The stored content and data hashes ("" where absent)."""
        root = self.at["/"]
        return str(plain(root.get(HASH_ATTR, ""))), str(plain(root.get(DATA_HASH_ATTR, "")))


def _parse(loaded: Loaded, where: str) -> CoefficientDatabase:
    parts = _Parts(loaded, where)
    ds, at, dataset, attr = parts.ds, parts.at, parts.dataset, parts.attr
    try:
        grid, priors = parts.header()
        coef: dict[str, Any] = {}
        maps: dict[str, Any] = {}
        holdout: dict[str, HoldoutError] = {}
        for var in VARIABLES:
            group = f"/pce/{var}"
            if group not in at:
                if var in REQUIRED_VARIABLES:
                    raise DatabaseError(f"{where}: missing group {group}")
                continue
            c = dataset(f"{group}/coef")
            if c.dtype != COEF_DTYPE:
                raise DatabaseError(
                    f"{where}: {group}/coef has dtype {c.dtype}, expected {COEF_DTYPE}"
                )
            coef[var] = c
            if f"{group}/holdout_rms_error" in ds:
                maps[var] = ds[f"{group}/holdout_rms_error"]
            ho = parts.holdout(group)
            if ho is not None:
                holdout[var] = ho
        return CoefficientDatabase(
            grid=grid,
            times_s=dataset("/times_s"),
            priors=priors,
            order=attr("/", "order"),
            indices=dataset("/pce/indices"),
            coef=coef,
            members=attr("/", "members"),
            holdout=holdout,
            created=attr("/", "created"),
            software_version=attr("/", "software_version"),
            content_sha256=parts.hashes()[0],
            data_sha256=parts.hashes()[1],
            error_maps=maps,
        )
    except InputError as exc:
        raise DatabaseError(f"{where}: inconsistent contents: {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise DatabaseError(f"{where}: malformed metadata: {exc}") from exc


def read_database(path: str | os.PathLike[str], *, verify: bool = True) -> CoefficientDatabase:
    """Read a whole coefficient database.

    Parameters
    ----------
    path : path-like
    verify : bool
        Recompute the content hash and compare it with the stored one.
        Structure and shapes are checked either way; every chunk's Fletcher-32
        checksum is checked by HDF5 either way.

    Returns
    -------
    CoefficientDatabase
        With ``content_sha256`` = the stored hash.

    Raises
    ------
    DatabaseError
        Missing file, not HDF5, wrong format or schema version, a missing or
        inconsistent dataset or attribute, a corrupted chunk, or (with
        ``verify``) a content-hash mismatch. Nothing is returned half-loaded.
    """
    with _reading(path) as (f, where):
        _check_schema(f, where)
        loaded = load(f, where)
    if verify:
        check_hashes(loaded, where)
    return _parse(loaded, where)


def database_data_sha256(path: str | os.PathLike[str]) -> str:
    """The stored ``data_sha256`` of a database (unverified; "" in a file without one)."""
    with _reading(path) as (f, _where):
        return str(plain(f.attrs.get(DATA_HASH_ATTR, "")))


def verify_database(path: str | os.PathLike[str]) -> str:
    """Check a database completely (as :func:`read_database` with ``verify=True``).

    Returns
    -------
    str
        The verified content hash.

    Raises
    ------
    DatabaseError
        Any problem :func:`read_database` reports.
    """
    return read_database(path, verify=True).content_sha256


def read_coefficient_step(
    path: str | os.PathLike[str], var: str, step: int
) -> npt.NDArray[np.float32]:
    """Read the coefficients of one variable at one time step, and nothing else.

    Reads the single chunk of that step. HDF5 checks the chunk's Fletcher-32
    checksum; the content hash is *not* checked (it needs the whole file): run
    :func:`verify_database` once after receiving the file.

    Parameters
    ----------
    path : path-like
    var : str
        ``"vx"``, ``"vy"`` or ``"depth"``.
    step : int
        Time-step index, ``0 <= step < T`` (negative counts from the end).

    Returns
    -------
    ndarray of float32, shape (P+1, ny, nx)
        In the variable's units (m s^-1 or m).

    Raises
    ------
    swarm.errors.InputError
        Unknown variable or step out of range.
    DatabaseError
        Unreadable file, wrong schema, variable absent, corrupted chunk.
    """
    if var not in VARIABLES:
        raise InputError(f"var: expected one of {VARIABLES}, got {var!r}")
    with _reading(path) as (f, where):
        _check_schema(f, where)
        name = f"pce/{var}/coef"
        if name not in f:
            raise DatabaseError(f"{where}: missing dataset /{name}")
        d = f[name]
        steps = int(d.shape[1])
        if (
            isinstance(step, bool)
            or not isinstance(step, int | np.integer)
            or not -steps <= step < steps
        ):
            raise InputError(f"step: expected an integer in [0, {steps}), got {step!r}")
        try:
            return np.asarray(d[:, int(step)], dtype=COEF_DTYPE)
        except OSError as exc:
            raise DatabaseError(f"{where}: cannot read /{name} step {step}: {exc}") from exc


# ----------------------------------------------------------------------------- transfer


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of the raw bytes of a file (the transfer hash), as 64 hex digits."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(_READ_BLOCK):
            h.update(block)
    return h.hexdigest()


def database_bytes_chunks(
    path: str | os.PathLike[str], chunk_size: int
) -> Iterator[tuple[int, bytes]]:
    """Split a file's raw bytes into numbered pieces for the network.

    Parameters
    ----------
    path : path-like
    chunk_size : int
        Bytes per piece, >= 1; the last piece may be shorter.

    Yields
    ------
    index : int
        0, 1, 2, ... in file order.
    data : bytes
        ``chunk_size`` bytes (fewer for the last piece). An empty file yields
        nothing.

    Notes
    -----
    Send :func:`file_sha256` of the file with the pieces, for
    :func:`assemble_chunks`.
    """
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise InputError(f"chunk_size: expected an integer >= 1 (bytes), got {chunk_size!r}")
    with open(path, "rb") as fh:
        index = 0
        while data := fh.read(chunk_size):
            yield index, data
            index += 1


def assemble_chunks(
    chunks: Iterable[tuple[int, bytes]],
    expected_sha256_of_file: str,
    *,
    out_path: str | os.PathLike[str] | None = None,
) -> bytes:
    """Reassemble the pieces of :func:`database_bytes_chunks` and check them.

    Pieces may arrive in any order; a repeated piece with identical bytes
    (a retransmission) is accepted.

    Parameters
    ----------
    chunks : iterable of (int, bytes)
        ``(index, data)`` pairs.
    expected_sha256_of_file : str
        :func:`file_sha256` of the original file (hex, any case).
    out_path : path-like, optional
        If given, the bytes are also written there atomically (temporary file
        and :func:`os.replace`) after the check.

    Returns
    -------
    bytes
        The file's bytes.

    Raises
    ------
    DatabaseError
        Missing indices, conflicting duplicates, or a SHA-256 mismatch.
    """
    pieces: dict[int, bytes] = {}
    for index, data in chunks:
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise DatabaseError(f"chunk index {index!r} is not a non-negative integer")
        if index in pieces and pieces[index] != data:
            raise DatabaseError(f"chunk {index} received twice with different bytes")
        pieces[index] = bytes(data)
    missing = sorted(set(range(len(pieces) and max(pieces) + 1)) - set(pieces))
    if missing:
        raise DatabaseError(f"missing chunks {missing[:10]}{' ...' if len(missing) > 10 else ''}")
    blob = b"".join(pieces[i] for i in range(len(pieces)))
    got = hashlib.sha256(blob).hexdigest()
    if got != expected_sha256_of_file.strip().lower():
        raise DatabaseError(
            f"file hash mismatch after assembling {len(pieces)} chunks: "
            f"expected {expected_sha256_of_file}, got {got}"
        )
    if out_path is not None:
        dest = Path(out_path)
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(blob)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, dest)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return blob
