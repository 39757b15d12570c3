"""The planner's surrogate on a reduced database: the same queries, nothing dense in memory.

:class:`ReducedSurrogate` is a :class:`~swarm.sensing.model.FieldSurrogate`
over a :class:`~swarm.pce.reduced.ReducedDatabase`: the velocity and depth
of given cells at a step, their Jacobians, and the surrogate's error, as
:class:`~swarm.sensing.model.VelocitySurrogate` gives them from a dense
database. It keeps only the reduced database's integers (the drifter water's
coefficients) and decodes the cells a query names, so its memory grows with the
water, not with the grid: what lets a companion computer plan on a catchment.

Off the drifter water the velocity, the depth and their Jacobians are 0 (a
drifter strands there). The error SD of a cell is, as for the dense database,
the largest hold-out RMS error over the cell and its 8 neighbours (their stored
values; a neighbour off the water counts 0), or, for a database without error
maps, the relative hold-out error of the step times the cell's root-mean-square
value over the prior.
"""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError
from swarm.pce.expansion import basis_norms
from swarm.pce.reduced import AnyDatabase, ReducedDatabase, read_any_database
from swarm.sensing.model import (
    FieldSurrogate,
    VelocitySurrogate,
    _checked_query,
    _values_and_grads,
)

__all__ = ["ReducedSurrogate", "open_surrogate"]

_NEIGHBOURS = np.array([(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], dtype=np.int64)


class ReducedSurrogate:
    """The :class:`~swarm.sensing.model.FieldSurrogate` of a reduced database."""

    def __init__(self, red: ReducedDatabase) -> None:
        if "vx" not in red.q or "vy" not in red.q:
            raise InputError("the reduced database has no velocity (vx, vy) coefficients")
        self.red = red
        self.k = len(red.priors)
        self.indices = red.indices
        self.shape = red.shape
        self._norms = basis_norms(red.indices)

    @property
    def has_depth(self) -> bool:
        """Whether the database holds a depth PCE (:meth:`depth_at`)."""
        return "depth" in self.red.q

    def _where(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], int, NDArray[np.int64]]:
        return _checked_query(self.k, self.shape, xi, step, cells)

    def at(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(v (n, 2), jac (n, 2, k)) at ``xi`` for the cells (n, 2) at ``step``."""
        x, t, flat = self._where(xi, step, cells)
        n = flat.size
        hit, col = self.red.locate(t, flat)
        coef = np.empty((self.indices.shape[0], n, 2))
        coef[..., 0] = self.red.gather("vx", hit, col)
        coef[..., 1] = self.red.gather("vy", hit, col)
        val, grad = _values_and_grads(coef.reshape(coef.shape[0], -1), self.indices, x)
        return val.reshape(n, 2), np.moveaxis(grad.reshape(self.k, n, 2), 0, -1)

    def depth_at(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(h (n,), jac (n, k)) of the water depth at ``xi`` for the cells (n, 2) at ``step``, m."""
        if not self.has_depth:
            raise InputError("this database has no depth PCE: depth rows need one")
        x, t, flat = self._where(xi, step, cells)
        val, grad = _values_and_grads(self.red.coef_at("depth", t, flat), self.indices, x)
        return val, grad.T

    def model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) surrogate error SD of a velocity component at the cells, m/s."""
        if "vx" in self.red.error_maps and "vy" in self.red.error_maps:
            ex, ey = self._neighbour_errors(("vx", "vy"), step, cells)
            return np.asarray(np.sqrt((0.5 * (ex**2 + ey**2)).max(axis=1)))
        (rx, mx), (ry, my) = (self._fallback(v, step, cells) for v in ("vx", "vy"))
        return np.asarray(max(rx, ry) * np.sqrt(0.5 * (mx + my)))

    def depth_model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) surrogate depth error SD at the cells, m."""
        if not self.has_depth:
            raise InputError("this database has no depth PCE: depth rows need one")
        if "depth" in self.red.error_maps:
            return np.asarray(self._neighbour_errors(("depth",), step, cells)[0].max(axis=1))
        rel, ms = self._fallback("depth", step, cells)
        return np.asarray(rel * np.sqrt(ms))

    def _neighbour_errors(
        self, names: tuple[str, ...], step: int, cells: ArrayLike
    ) -> list[NDArray[np.float64]]:
        """(n, 9) stored hold-out RMS errors of each cell's 3 x 3 block, per variable."""
        _, s, _ = self._where(np.zeros(self.k), step, cells)  # the step checked
        ny, nx = self.shape[1:]
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        rows = np.clip(c[:, None, 0] + _NEIGHBOURS[None, :, 0], 0, ny - 1)
        cols = np.clip(c[:, None, 1] + _NEIGHBOURS[None, :, 1], 0, nx - 1)
        hit, col = self.red.locate(s, (rows * nx + cols).reshape(-1))
        out = []
        for var in names:
            e = np.zeros(hit.size)
            e[hit] = np.asarray(self.red.error_maps[var])[col[hit]]
            out.append(e.reshape(-1, 9))
        return out

    def _fallback(self, var: str, step: int, cells: ArrayLike) -> tuple[float, NDArray[np.float64]]:
        """The step's relative hold-out error, and the cells' mean square over the prior."""
        _, t, flat = self._where(np.zeros(self.k), step, cells)
        coef = self.red.coef_at(var, t, flat)
        ms = coef[0] ** 2 + (coef[1:] ** 2 * self._norms[1:, None]).sum(axis=0)
        h = self.red.holdout.get(var)
        rel = 0.0
        if h is not None:
            per = h.masked_per_step if h.masked_per_step is not None else h.per_step
            rel = float(np.nan_to_num(np.asarray(per, dtype=np.float64)[t], nan=0.0))
        return rel, ms


def open_surrogate(path: str | os.PathLike[str]) -> tuple[AnyDatabase, FieldSurrogate]:
    """A database file of either form, verified, and the planner's surrogate on it.

    Raises
    ------
    swarm.pce.errors.DatabaseError
        What :func:`~swarm.pce.database.read_database` or
        :func:`~swarm.pce.reduced.read_reduced` reports.
    """
    db = read_any_database(path)
    if isinstance(db, ReducedDatabase):
        return db, ReducedSurrogate(db)
    return db, VelocitySurrogate(db)
