"""The coefficient database as an object: :class:`CoefficientDatabase`, checked on construction.

Reading and writing it as HDF5 is :mod:`swarm.pce.database`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np
import numpy.typing as npt

from swarm import __version__
from swarm.errors import InputError
from swarm.pce.expansion import PCE, HoldoutError, multi_indices
from swarm.pce.grid import GridInfo
from swarm.pce.sampling import Prior

__all__ = [
    "COEF_DTYPE",
    "REQUIRED_VARIABLES",
    "VARIABLES",
    "VARIABLE_UNITS",
    "CoefficientDatabase",
]

#: Variables a database may hold, in file order.
VARIABLES: tuple[str, ...] = ("vx", "vy", "depth")
#: Variables every database holds (eq. 5 is in the velocities).
REQUIRED_VARIABLES: tuple[str, ...] = ("vx", "vy")
#: Units of each variable's coefficients.
VARIABLE_UNITS: dict[str, str] = {"vx": "m s-1", "vy": "m s-1", "depth": "m"}
#: Storage dtype of the coefficients.
COEF_DTYPE = np.dtype(np.float32)


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclass(frozen=True, eq=False)
class CoefficientDatabase:
    """PCE coefficients of the flow fields of one scenario, as stored on disk.

    Parameters
    ----------
    grid : GridInfo
    times_s : ndarray of float64, shape (T,)
        Times of the steps, s, finite and strictly increasing.
    priors : tuple of Prior, length k
        Parameter priors, in the column order of ``indices``.
    order : int
        Total polynomial order ``p``.
    indices : ndarray of int64, shape (P+1, k)
        Must equal ``multi_indices(k, order)``.
    coef : dict of str to ndarray of float32, shape (P+1, T, ny, nx)
        Coefficients per variable (``"vx"``, ``"vy"`` in m s^-1, required;
        ``"depth"`` in m, optional); rounded to float32 on construction.
    members : int
        Ensemble members the expansion was fitted on, >= P+1.
    holdout : dict of str to HoldoutError
        Hold-out error per variable; variables without one are absent.
    created : str
        ISO 8601 creation time; defaults to now (UTC).
    software_version : str
        Version of ``swarm`` that wrote it; defaults to the running one.
    content_sha256 : str
        Content hash (:mod:`swarm.pce.database`); set by :func:`read_database`, empty
        on an object built in memory.
    data_sha256 : str
        The hash of the same contents without the creation time: equal for two
        builds of the same numbers; set by :func:`read_database`, else empty.
    error_maps : dict of str to ndarray of float32, shape (T, ny, nx)
        Optional per-cell root-mean-square hold-out error of each variable,
        in its units, >= 0.

    Raises
    ------
    swarm.errors.InputError
        Inconsistent shapes, unknown or missing variables, bad values.
    """

    grid: GridInfo
    times_s: npt.NDArray[np.float64]
    priors: tuple[Prior, ...]
    order: int
    indices: npt.NDArray[np.int64]
    coef: Mapping[str, npt.NDArray[np.floating[Any]]]
    members: int
    holdout: dict[str, HoldoutError] = field(default_factory=dict)
    created: str = field(default_factory=_now_iso)
    software_version: str = __version__
    content_sha256: str = ""
    data_sha256: str = ""
    error_maps: Mapping[str, npt.NDArray[np.floating[Any]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.grid, GridInfo):
            raise InputError(f"grid: expected GridInfo, got {type(self.grid).__name__}")
        times = np.array(self.times_s, dtype=np.float64)
        if times.ndim != 1 or times.size < 1 or not np.all(np.isfinite(times)):
            raise InputError(f"times_s: expected a finite 1-D array, got shape {times.shape}")
        if np.any(np.diff(times) <= 0):
            raise InputError("times_s: must be strictly increasing")
        priors = tuple(self.priors)
        if not priors or not all(isinstance(p, Prior) for p in priors):
            raise InputError("priors: expected a non-empty sequence of Prior")
        order = self.order
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 0:
            raise InputError(f"order: expected an integer >= 0, got {order!r}")
        order = int(order)
        idx = np.array(self.indices, dtype=np.int64)
        if idx.shape != (idx.shape[0], len(priors)) or idx.ndim != 2:
            raise InputError(f"indices: expected shape (P+1, {len(priors)}), got {idx.shape}")
        if not np.array_equal(idx, multi_indices(len(priors), order)):
            raise InputError(f"indices: not multi_indices(k={len(priors)}, order={order})")
        shape = (idx.shape[0], times.size, self.grid.ny, self.grid.nx)
        unknown = sorted(set(self.coef) - set(VARIABLES))
        if unknown:
            raise InputError(f"coef: unknown variables {unknown}; expected some of {VARIABLES}")
        missing = [v for v in REQUIRED_VARIABLES if v not in self.coef]
        if missing:
            raise InputError(f"coef: missing required variables {missing}")
        coef: dict[str, npt.NDArray[np.float32]] = {}
        for var in VARIABLES:
            if var not in self.coef:
                continue
            c = np.ascontiguousarray(self.coef[var], dtype=COEF_DTYPE)
            if c.shape != shape:
                raise InputError(f"coef[{var!r}]: expected shape {shape}, got {c.shape}")
            if not np.all(np.isfinite(c)):
                raise InputError(f"coef[{var!r}]: non-finite values (after rounding to float32)")
            coef[var] = c
        m = self.members
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < idx.shape[0]:
            raise InputError(f"members: expected an integer >= P+1 = {idx.shape[0]}, got {m!r}")
        holdout: dict[str, HoldoutError] = {}
        for var, h in self.holdout.items():
            if var not in coef:
                raise InputError(f"holdout[{var!r}]: no coefficients for that variable")
            holdout[var] = _checked_holdout(var, h, times.size)
        try:
            datetime.fromisoformat(self.created)
        except (TypeError, ValueError) as exc:
            raise InputError(f"created: not an ISO 8601 time: {self.created!r}") from exc
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "priors", priors)
        object.__setattr__(self, "order", order)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "members", int(m))
        object.__setattr__(self, "holdout", holdout)
        maps: dict[str, npt.NDArray[np.float32]] = {}
        for var, e in self.error_maps.items():
            if var not in coef:
                raise InputError(f"error_maps[{var!r}]: no coefficients for that variable")
            arr = np.ascontiguousarray(e, dtype=COEF_DTYPE)
            if arr.shape != shape[1:]:
                raise InputError(
                    f"error_maps[{var!r}]: expected shape {shape[1:]}, got {arr.shape}"
                )
            if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
                raise InputError(f"error_maps[{var!r}]: values must be finite and >= 0")
            maps[var] = arr
        object.__setattr__(self, "error_maps", maps)

    @property
    def variables(self) -> tuple[str, ...]:
        """Variables present, in file order."""
        return tuple(self.coef)

    def pce(self, var: str) -> PCE:
        """The expansion of one variable (coefficients as float64), with the priors.

        Parameters
        ----------
        var : str
            ``"vx"``, ``"vy"`` or ``"depth"`` (if present).

        Returns
        -------
        PCE
            Output shape (T, ny, nx); use :meth:`PCE.linear_coefficients` for eq. 5.
        """
        if var not in self.coef:
            raise InputError(f"var: {var!r} not in this database (has {self.variables})")
        coef = self.coef[var].astype(np.float64)
        return PCE(order=self.order, indices=self.indices, coef=coef, priors=self.priors)

    @classmethod
    def from_pces(
        cls,
        grid: GridInfo,
        times_s: npt.ArrayLike,
        pces: Mapping[str, PCE],
        *,
        members: int,
        holdout: Mapping[str, HoldoutError] | None = None,
        error_maps: Mapping[str, npt.ArrayLike] | None = None,
    ) -> CoefficientDatabase:
        """Build a database from fitted expansions of each variable.

        Parameters
        ----------
        grid : GridInfo
        times_s : array_like, shape (T,)
            Step times, s.
        pces : mapping of str to PCE
            One expansion per variable, all with output shape (T, ny, nx), the
            same order and the same priors (given to ``fit_pce(transform=)``).
        members : int
            Ensemble size used in the fit.
        holdout : mapping of str to HoldoutError, optional
        error_maps : mapping of str to array_like (T, ny, nx), optional
            Per-cell hold-out RMS error of each variable.

        Returns
        -------
        CoefficientDatabase
        """
        if not pces:
            raise InputError("pces: need at least one expansion")
        first = next(iter(pces.values()))
        if first.priors is None:
            raise InputError("pces: the expansions carry no priors; fit with transform=priors")
        for var, p in pces.items():
            if p.order != first.order or p.priors != first.priors:
                raise InputError(f"pces[{var!r}]: order or priors differ from the others")
        return cls(
            grid=grid,
            times_s=np.asarray(times_s, dtype=np.float64),
            priors=first.priors,
            order=first.order,
            indices=first.indices,
            coef={v: np.asarray(p.coef) for v, p in pces.items()},
            members=members,
            holdout=dict(holdout or {}),
            error_maps={v: np.asarray(e) for v, e in (error_maps or {}).items()},
        )


def _checked_holdout(var: str, h: HoldoutError, steps: int) -> HoldoutError:
    if not isinstance(h, HoldoutError):
        raise InputError(f"holdout[{var!r}]: expected HoldoutError, got {type(h).__name__}")
    per = np.asarray(h.per_step, dtype=np.float64)
    if per.shape != (steps,):
        raise InputError(f"holdout[{var!r}].per_step: expected shape ({steps},), got {per.shape}")
    if (h.masked_overall is None) != (h.masked_per_step is None):
        raise InputError(f"holdout[{var!r}]: masked_overall and masked_per_step go together")
    mper = None
    if h.masked_per_step is not None:
        mper = np.asarray(h.masked_per_step, dtype=np.float64)
        if mper.shape != (steps,):
            raise InputError(
                f"holdout[{var!r}].masked_per_step: expected shape ({steps},), got {mper.shape}"
            )
    return HoldoutError(
        overall=float(h.overall),
        per_step=per,
        masked_overall=None if h.masked_overall is None else float(h.masked_overall),
        masked_per_step=mper,
    )
