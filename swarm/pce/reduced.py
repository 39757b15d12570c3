"""A coefficient database small enough for a UAV's radio: drifter water only, quantised.

A dense database (:mod:`swarm.pce.database`) stores every Hermite coefficient of
every cell and step. Most of it describes water no drifter can be in: where no
ensemble member has the drifters' draft of water at a step, a drifter strands and
the velocity there does not matter to the planner. :class:`ReducedDatabase` keeps
the coefficients of the *drifter water* only (a cell at a step where some member
reaches the draft), quantised to a fixed step per variable (``quanta``: 1 mm/s
and 1 mm by default, i.e. each coefficient within half a millimetre of the
dense one), and stores them as integers that HDF5's shuffle and gzip compress
well. On the Big Tujunga crop the design study (docs/scale.md) kept 6.4 % of the
cells and steps, 89 to 129 times smaller than the dense float32 (compressed there
with Zstandard, not this file's gzip), for at most 0.10 points more hold-out
error on the drifter water.

Layout (HDF5, format ``floodswarm-pce-reduced``, schema 1; the root, ``grid``,
``times_s`` and ``params`` as in the dense file, with its two hashes)::

    /water/offsets   int64 (T+1,)   step t's kept cells are cells[offsets[t]:offsets[t+1]]
    /water/cells     int32 (M,)     flat cell index row * nx + col, ascending within a step
    /water  attrs    draft_m
    /pce/indices     int64 (P+1, k)
    /pce/<var>/q     int16 or int32 (P+1, M)   coefficient / quantum, rounded
    /pce/<var> attrs quantum, units; hold-out errors as in the dense file
    /pce/<var>/holdout_rms_error   float32 (M,)  (optional) on the same cells

Queries (:meth:`ReducedDatabase.coef_at`) return float64 coefficients of given
cells at a step, zero outside the drifter water, by a binary search in the step's
sorted cell list.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt

from swarm.errors import InputError
from swarm.pce.coefficients import CoefficientDatabase, GridInfo, _now_iso
from swarm.pce.database import (
    VARIABLE_UNITS,
    VARIABLES,
    DatabaseError,
    _check_schema,
    _Parts,
    _reading,
    _write_atomic,
    _write_header,
    _write_holdout,
)
from swarm.pce.expansion import HoldoutError
from swarm.pce.h5hash import check_hashes, load
from swarm.pce.sampling import Prior

__all__ = [
    "DEFAULT_MARGIN_CELLS",
    "DEFAULT_QUANTA",
    "REDUCED_FORMAT",
    "AnyDatabase",
    "ReducedDatabase",
    "ReductionScore",
    "database_format",
    "drifter_water",
    "grow_water",
    "quantise",
    "read_any_database",
    "read_reduced",
    "reduction_sums",
    "score_reduction",
    "write_reduced",
]

#: Value of the root ``format`` attribute of a reduced database.
REDUCED_FORMAT = "floodswarm-pce-reduced"
#: Quantisation step per variable, in its units (m s^-1, m).
DEFAULT_QUANTA: Mapping[str, float] = {"vx": 1e-3, "vy": 1e-3, "depth": 1e-3}
_GZIP = {"compression": "gzip", "compression_opts": 9, "shuffle": True, "fletcher32": True}


@dataclass(frozen=True, eq=False)
class ReducedDatabase:
    """The drifter-water coefficients of a database, quantised (module docstring).

    Build one with :meth:`from_dense`; write and read it with :func:`write_reduced`
    and :func:`read_reduced`.
    """

    grid: GridInfo
    times_s: npt.NDArray[np.float64]
    priors: tuple[Prior, ...]
    order: int
    indices: npt.NDArray[np.int64]
    members: int
    draft_m: float
    offsets: npt.NDArray[np.int64]
    cells: npt.NDArray[np.int32]
    q: Mapping[str, npt.NDArray[np.integer[Any]]]
    quanta: Mapping[str, float]
    holdout: dict[str, HoldoutError] = field(default_factory=dict)
    error_maps: Mapping[str, npt.NDArray[np.float32]] = field(default_factory=dict)
    created: str = field(default_factory=_now_iso)
    software_version: str = ""
    #: the ``data_sha256`` of the dense database it was made from ("" if unknown)
    source_data_sha256: str = ""
    content_sha256: str = ""
    data_sha256: str = ""

    def __post_init__(self) -> None:
        t = int(np.asarray(self.times_s).size)
        off = np.asarray(self.offsets)
        if off.shape != (t + 1,) or off[0] != 0 or (np.diff(off) < 0).any():
            raise InputError(f"offsets: expected {t + 1} non-decreasing values from 0")
        m = int(off[-1])
        cells = np.asarray(self.cells)
        if cells.shape != (m,):
            raise InputError(f"cells: expected {m} cells (offsets[-1]), got {cells.shape}")
        n = self.grid.ny * self.grid.nx
        if m and (cells.min() < 0 or cells.max() >= n):
            raise InputError(f"cells: a cell index outside the {self.grid.ny}x{self.grid.nx} grid")
        for a, b in itertools.pairwise(off):
            if (np.diff(cells[a:b]) <= 0).any():
                raise InputError("cells: not strictly ascending within a step")
        p1 = int(np.asarray(self.indices).shape[0])
        for var, q in self.q.items():
            if var not in VARIABLES:
                raise InputError(f"q: unknown variable {var!r}")
            if q.shape != (p1, m):
                raise InputError(f"q[{var!r}]: expected shape ({p1}, {m}), got {q.shape}")
            if not (self.quanta.get(var, 0.0) > 0 and np.isfinite(self.quanta[var])):
                raise InputError(f"quanta[{var!r}] must be > 0 and finite")
        for var, e in self.error_maps.items():
            if var not in self.q or np.asarray(e).shape != (m,):
                raise InputError(f"error_maps[{var!r}]: expected shape ({m},) of a stored variable")
        if not self.draft_m > 0:
            raise InputError(f"draft_m must be > 0, got {self.draft_m}")

    # ------------------------------------------------------------------ building

    @classmethod
    def from_dense(
        cls,
        db: CoefficientDatabase,
        water: npt.ArrayLike,
        *,
        draft_m: float,
        quanta: Mapping[str, float] = DEFAULT_QUANTA,
        source_data_sha256: str = "",
    ) -> ReducedDatabase:
        """Keep ``db``'s coefficients where ``water`` (bool (T, ny, nx)) is True, quantised.

        ``water`` is the drifter water: where some ensemble member has at least
        ``draft_m`` of water at that step (the build knows its members; see
        :func:`swarm.pce.build.build_database`). ``source_data_sha256``: the dense
        file's ``data_sha256`` (default: ``db``'s, set when it was read from a file),
        recorded so a ground can check the reduced file is its own database's.

        Raises
        ------
        InputError
            ``water`` not of the database's (T, ny, nx), a quantum <= 0, or a
            variable without a quantum.
        """
        w = np.asarray(water)
        t, ny, nx = db.coef["vx"].shape[1:]
        if w.dtype != np.bool_ or w.shape != (t, ny, nx):
            raise InputError(
                f"water: expected bool of shape {(t, ny, nx)}, got {w.dtype} {w.shape}"
            )
        flat = w.reshape(t, -1)
        counts = flat.sum(axis=1)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        cells = np.concatenate([np.flatnonzero(flat[i]) for i in range(t)]).astype(np.int32)
        p1 = db.indices.shape[0]
        q: dict[str, npt.NDArray[np.integer[Any]]] = {}
        maps: dict[str, npt.NDArray[np.float32]] = {}
        for var, c in db.coef.items():
            step = float(quanta.get(var, 0.0))
            if not (step > 0 and np.isfinite(step)):
                raise InputError(f"quanta[{var!r}] must be > 0 and finite, got {quanta.get(var)}")
            r = quantise(np.asarray(c).reshape(p1, t, -1)[:, flat], step)  # masked first
            top = np.abs(r).max(initial=0.0)
            if not np.isfinite(top) or top > np.iinfo(np.int32).max:
                raise InputError(
                    f"{var}: a coefficient is not finite or over {np.iinfo(np.int32).max} quanta"
                    f" of {step:g}: use a larger quantum"
                )
            q[var] = r.astype(np.int32 if top > np.iinfo(np.int16).max else np.int16)
            if var in db.error_maps:
                maps[var] = np.asarray(db.error_maps[var], dtype=np.float32).reshape(t, -1)[flat]
        return cls(
            grid=db.grid, times_s=db.times_s, priors=tuple(db.priors), order=db.order,
            indices=db.indices, members=db.members, draft_m=float(draft_m), offsets=offsets,
            cells=cells, q=q, quanta={v: float(quanta[v]) for v in q}, holdout=dict(db.holdout),
            error_maps=maps, created=db.created, software_version=db.software_version,
            source_data_sha256=source_data_sha256 or db.data_sha256,
        )  # fmt: skip

    # ------------------------------------------------------------------ queries

    @property
    def shape(self) -> tuple[int, int, int]:
        """(T, ny, nx) of the fields it describes."""
        return int(self.times_s.size), self.grid.ny, self.grid.nx

    @property
    def kept_fraction(self) -> float:
        """Share of the cells and steps in drifter water."""
        t, ny, nx = self.shape
        return float(self.offsets[-1]) / float(t * ny * nx)

    def water(self, step: int) -> npt.NDArray[np.int32]:
        """The flat cell indices in drifter water at ``step``, ascending."""
        return self.cells[self.offsets[step] : self.offsets[step + 1]]

    def locate(
        self, step: int, cells: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.int64]]:
        """Which flat ``cells`` are in the water at ``step``, and where their columns are.

        Returns ``(hit (n,), col (n,))``: for a hit, ``q[var][:, col]`` is its row.
        """
        t = self.shape[0]
        if not 0 <= step < t:
            raise InputError(f"step {step} outside 0..{t - 1}")
        want = np.asarray(cells, dtype=np.int64).reshape(-1)
        a, b = int(self.offsets[step]), int(self.offsets[step + 1])
        kept = self.cells[a:b]
        pos = np.searchsorted(kept, want)
        hit = pos < kept.size
        hit[hit] = kept[pos[hit]] == want[hit]
        return hit, a + pos

    def coef_at(self, var: str, step: int, cells: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(P+1, n) coefficients of ``var`` at flat ``cells`` and ``step``; 0 off the water."""
        if var not in self.q:
            raise InputError(f"no variable {var!r} (have {', '.join(self.q)})")
        hit, col = self.locate(step, cells)
        return self.gather(var, hit, col)

    def gather(
        self, var: str, hit: npt.NDArray[np.bool_], col: npt.NDArray[np.int64]
    ) -> npt.NDArray[np.float64]:
        """(P+1, n) coefficients of ``var`` at the cells :meth:`locate` found; 0 off the water."""
        out = np.zeros((self.indices.shape[0], hit.size))
        out[:, hit] = self.q[var][:, col[hit]] * self.quanta[var]
        return out

    def step_coef(self, var: str, step: int) -> npt.NDArray[np.float64]:
        """(P+1, ny * nx) float64 coefficients of ``var`` at ``step``, 0 off the water."""
        out = np.zeros((self.indices.shape[0], self.grid.ny * self.grid.nx))
        a, b = int(self.offsets[step]), int(self.offsets[step + 1])
        out[:, self.cells[a:b]] = self.q[var][:, a:b] * self.quanta[var]
        return out

    def dense(self, var: str) -> npt.NDArray[np.float32]:
        """(P+1, T, ny, nx) float32 coefficients of ``var``, 0 off the water (small grids)."""
        t, ny, nx = self.shape
        out = np.zeros((self.indices.shape[0], t, ny * nx), dtype=np.float32)
        for i in range(t):
            a, b = int(self.offsets[i]), int(self.offsets[i + 1])
            out[:, i, self.cells[a:b]] = self.q[var][:, a:b] * self.quanta[var]
        return out.reshape(-1, t, ny, nx)


# ----------------------------------------------------------------------------- scoring


#: cells of margin around the training members' drifter water (see :func:`drifter_water`)
DEFAULT_MARGIN_CELLS = 1


def drifter_water(
    depth: npt.ArrayLike, draft_m: float, *, margin_cells: int = DEFAULT_MARGIN_CELLS
) -> npt.NDArray[np.bool_]:
    """(T, ny, nx): where some member of ``depth`` (n, T, ny, nx) has ``draft_m`` of water,
    grown by ``margin_cells`` (the 8 neighbours, per step) for the water of members the
    ensemble did not run. On the canyon (``swarm ground ensemble --members 20 --holdout 10
    --order 1 --reduced R --margin M``, 2026-12-22) no margin cost up to 4.8 points of
    hold-out error on drifter water (vy 0.213 -> 0.261), one cell at most 0.1, three none
    to the printed 3 decimals, keeping 18.0, 22.0 and 30.4 % of the cells and steps."""
    d = np.asarray(depth)
    if d.ndim != 4:
        raise InputError(f"depth: expected (members, T, ny, nx), got shape {d.shape}")
    return grow_water((d >= draft_m).any(axis=0), margin_cells)


def grow_water(water: npt.ArrayLike, margin_cells: int) -> npt.NDArray[np.bool_]:
    """``water`` (bool (T, ny, nx)) grown by ``margin_cells`` into the 8 neighbours, per step."""
    w = np.asarray(water, dtype=bool)
    if margin_cells < 0:
        raise InputError(f"margin_cells must be >= 0, got {margin_cells}")
    if margin_cells:
        from scipy.ndimage import binary_dilation

        w = binary_dilation(w, structure=np.ones((1, 3, 3), bool), iterations=margin_cells)
    return np.asarray(w)


def quantise(coef: npt.ArrayLike, step: float) -> npt.NDArray[np.float64]:
    """``coef`` as a whole number of quanta ``step`` (float64, rounded to the nearest)."""
    return np.rint(np.asarray(coef, dtype=np.float64) / step)


@dataclass(frozen=True)
class ReductionScore:
    """Relative L2 hold-out errors on the hold-out members' own drifter water, per variable:
    of the dense database and of the reduced one (the #19 budget: at most 0.01 more)."""

    dense: dict[str, float]
    reduced: dict[str, float]

    @classmethod
    def from_sums(cls, sums: Mapping[str, npt.NDArray[np.float64]]) -> ReductionScore:
        """From :func:`reduction_sums` added up per variable."""
        rel = {
            v: np.sqrt(s[:2] / s[2]) if s[2] > 0 else np.full(2, np.nan) for v, s in sums.items()
        }
        return cls(
            dense={v: float(r[0]) for v, r in rel.items()},
            reduced={v: float(r[1]) for v, r in rel.items()},
        )

    def worst_increase(self) -> float:
        """The largest increase of the error by the reduction, over the variables."""
        return max((self.reduced[v] - self.dense[v] for v in self.dense), default=0.0)


def score_reduction(
    db: CoefficientDatabase,
    red: ReducedDatabase,
    xi_test: npt.ArrayLike,
    test: Mapping[str, npt.ArrayLike],
) -> ReductionScore:
    """Score ``db`` and its reduction ``red`` on hold-out members, one step at a time.

    ``test`` holds the members' outputs (n, T, ny, nx) per variable, ``depth``
    among them (its draft is ``red.draft_m``); a member's drifter water is where
    its own depth reaches the draft. Memory: one step's fields at a time.
    """
    from swarm.pce.expansion import _as_xi, _design

    xi = _as_xi(xi_test, len(db.priors))
    psi = _design(xi, db.indices)  # (n, P+1)
    depth = np.asarray(test["depth"])
    t = red.shape[0]
    sums = {v: np.zeros(3) for v in red.q}  # dense error^2, reduced error^2, value^2
    for step in range(t):
        water = depth[:, step].reshape(depth.shape[0], -1) >= red.draft_m  # (n, cells)
        for var in red.q:
            ref = np.asarray(test[var])[:, step].reshape(water.shape)
            dense = psi @ np.asarray(db.coef[var][:, step], dtype=np.float64).reshape(
                psi.shape[1], -1
            )
            sums[var] += reduction_sums(dense, psi @ red.step_coef(var, step), ref, water)
    return ReductionScore.from_sums(sums)


def reduction_sums(
    dense: npt.NDArray[np.float64], reduced: npt.NDArray[np.float64],
    ref: npt.NDArray[np.float64], water: npt.NDArray[np.bool_],
) -> npt.NDArray[np.float64]:  # fmt: skip
    """(3,): the squared errors of ``dense`` and ``reduced`` predictions against ``ref``
    and the squared ``ref``, summed where ``water`` (all of one shape)."""
    return np.array(
        [
            ((dense - ref)[water] ** 2).sum(),
            ((reduced - ref)[water] ** 2).sum(),
            (ref[water] ** 2).sum(),
        ]
    )


# ----------------------------------------------------------------------------- file


def write_reduced(path: str | os.PathLike[str], db: ReducedDatabase) -> str:
    """Write ``db`` to one HDF5 file, atomically; its content hash (as the dense writer)."""
    if not isinstance(db, ReducedDatabase):
        raise InputError(f"db: expected ReducedDatabase, got {type(db).__name__}")

    def write(f: h5py.File) -> None:
        _write_header(f, REDUCED_FORMAT, db)
        f.attrs["source_data_sha256"] = db.source_data_sha256
        w = f.create_group("water")
        w.attrs["draft_m"] = np.float64(db.draft_m)
        w.create_dataset("offsets", data=db.offsets)
        w.create_dataset("cells", data=db.cells, chunks=True if db.cells.size else None, **_GZIP)
        pce = f.create_group("pce")
        pce.create_dataset("indices", data=db.indices)
        for var, q in db.q.items():
            vg = pce.create_group(var)
            vg.attrs["units"] = VARIABLE_UNITS[var]
            vg.attrs["quantum"] = np.float64(db.quanta[var])
            vg.create_dataset("q", data=q, chunks=True if q.size else None, **_GZIP)
            _write_holdout(vg, db.holdout.get(var))
            if var in db.error_maps:
                vg.create_dataset(
                    "holdout_rms_error", data=db.error_maps[var],
                    chunks=True if q.size else None, **_GZIP,
                )  # fmt: skip

    return _write_atomic(path, write)


def read_reduced(path: str | os.PathLike[str], *, verify: bool = True) -> ReducedDatabase:
    """Read a reduced database (with ``verify``: its two hashes checked).

    Raises
    ------
    DatabaseError
        Missing file, not HDF5, another format or schema, missing or inconsistent
        contents, or (with ``verify``) a hash mismatch.
    """
    with _reading(path) as (f, where):
        _check_schema(f, where, REDUCED_FORMAT)
        loaded = load(f, where)
    if verify:
        check_hashes(loaded, where)
    parts = _Parts(loaded, where)
    try:
        grid, priors = parts.header()
        q: dict[str, Any] = {}
        quanta: dict[str, float] = {}
        holdout: dict[str, HoldoutError] = {}
        maps: dict[str, Any] = {}
        for var in VARIABLES:
            group = f"/pce/{var}"
            if group not in parts.at:
                continue
            q[var] = parts.dataset(f"{group}/q")
            quanta[var] = float(parts.attr(group, "quantum"))
            ho = parts.holdout(group)
            if ho is not None:
                holdout[var] = ho
            if f"{group}/holdout_rms_error" in parts.ds:
                maps[var] = parts.ds[f"{group}/holdout_rms_error"]
        content, data = parts.hashes()
        return ReducedDatabase(
            grid=grid, times_s=parts.dataset("/times_s"), priors=priors,
            order=int(parts.attr("/", "order")), indices=parts.dataset("/pce/indices"),
            members=int(parts.attr("/", "members")), draft_m=float(parts.attr("/water", "draft_m")),
            offsets=parts.dataset("/water/offsets"), cells=parts.dataset("/water/cells"), q=q,
            quanta=quanta, holdout=holdout, error_maps=maps, created=parts.attr("/", "created"),
            software_version=parts.attr("/", "software_version"), content_sha256=content,
            data_sha256=data, source_data_sha256=str(parts.attr("/", "source_data_sha256")),
        )  # fmt: skip
    except InputError as exc:
        raise DatabaseError(f"{where}: inconsistent contents: {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise DatabaseError(f"{where}: malformed metadata: {exc}") from exc


#: a coefficient database of either form: both have the grid, times and priors
AnyDatabase = CoefficientDatabase | ReducedDatabase


def database_format(path: str | os.PathLike[str]) -> str:
    """The root ``format`` of a database file: dense (``FORMAT``) or :data:`REDUCED_FORMAT`."""
    with _reading(path) as (f, _where):
        return str(f.attrs.get("format", ""))


def read_any_database(path: str | os.PathLike[str], *, verify: bool = True) -> AnyDatabase:
    """A database file of either form, by its ``format`` (both verified the same way)."""
    from swarm.pce.database import read_database

    if database_format(path) == REDUCED_FORMAT:
        return read_reduced(path, verify=verify)
    return read_database(path, verify=verify)
