"""The linear measurement model of the planner and the estimator, from a PCE database.

A drifter in cell (i, j) at database step t reports its velocity (vx, vy).
The database's PCE gives both as polynomials of the normalised parameters xi
(prior standard deviations). Linearised at a point xi0 (the prior mean 0 at
first, later the latest estimate):

    v(xi) ~= v(xi0) + J(i, j, t) (xi - xi0),    J = dv/dxi, shape (2, k),

which for a first-order PCE is exact and is eq. 5 of the PCE paper in
normalised units (c = J / sigma in physical units). The rows J are what the
design criteria score; ``v(xi0) - J xi0`` is the intercept the estimator
subtracts.

Model error: the PCE is a surrogate. Databases written by
:func:`swarm.pce.build.build_database` carry the hold-out RMS error of vx and
vy per cell and step; the surrogate's error standard deviation in a cell is
the largest of those over the cell and its 8 neighbours (a drifter's cell is
known to a cell, and the error is concentrated at the moving wet/dry edge).
On the canyon this made the errors of unseen members calibrated: |error| /
sigma had a 90th percentile of 1.2 (3.6 with the per-step fallback below).
For a database without the maps, the relative hold-out error per step at the
wet/dry edge times the cell's root-mean-square velocity over the prior
(``sqrt(mean^2 + var)``) is used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError
from swarm.pce.database import CoefficientDatabase
from swarm.pce.expansion import basis_norms, hermite_he

__all__ = ["FieldSurrogate", "LinearModel", "VelocitySurrogate", "linear_model"]


@runtime_checkable
class FieldSurrogate(Protocol):
    """What a planner reads of a surrogate: velocities, depths, their Jacobians and errors.

    :class:`VelocitySurrogate` (the global PCE) and
    :class:`~swarm.sensing.local.LocalSurrogate` (the ground's re-fit around
    the posterior) both are one.
    """

    k: int
    #: (database steps, ny, nx)
    shape: tuple[int, int, int]

    def at(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(v (n, 2), jac (n, 2, k)) at ``xi`` for cells (n, 2) at database ``step``."""
        ...

    def depth_at(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(h (n,), jac (n, k)) of the depth."""
        ...

    def model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) error SD of a velocity component, m/s."""
        ...

    def depth_model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) error SD of the depth, m."""
        ...


@dataclass(frozen=True)
class LinearModel:
    """Velocities and their Jacobian at a linearisation point, for every cell and step.

    Attributes
    ----------
    xi0 : ndarray (k,)
        Linearisation point (normalised parameters).
    v0 : ndarray (T, ny, nx, 2)
        (vx, vy) at ``xi0``, m/s.
    jac : ndarray (T, ny, nx, 2, k)
        d(vx, vy)/dxi at ``xi0``, m/s per prior standard deviation.
    sigma_model : ndarray (T, ny, nx)
        Standard deviation of the surrogate's error per cell and step, m/s.
    std_prior : ndarray (T, ny, nx, 2)
        Prior standard deviation of (vx, vy) under the PCE, m/s.
    """

    xi0: NDArray[np.float64]
    v0: NDArray[np.float64]
    jac: NDArray[np.float64]
    sigma_model: NDArray[np.float64]
    std_prior: NDArray[np.float64]

    @property
    def k(self) -> int:
        """Number of parameters."""
        return int(self.jac.shape[-1])

    @property
    def steps(self) -> int:
        """Number of database steps."""
        return int(self.jac.shape[0])

    def rows(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n, 2, k) rows of the drops in ``cells`` (n, 2) at database ``step``."""
        t = self._step(step)
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        return self.jac[t, c[:, 0], c[:, 1]]

    def intercept(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n, 2) ``v(xi0) - J xi0``: the measurement minus it is ``J xi + error``."""
        t = self._step(step)
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        return self.v0[t, c[:, 0], c[:, 1]] - self.jac[t, c[:, 0], c[:, 1]] @ self.xi0

    def model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) surrogate error standard deviation of the drops, m/s."""
        t = self._step(step)
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        return self.sigma_model[t, c[:, 0], c[:, 1]]

    def _step(self, step: int) -> int:
        t = int(step)
        if not 0 <= t < self.steps:
            raise InputError(f"step {t} is outside the database's 0..{self.steps - 1}")
        return t


def _checked_query(
    k: int, shape: tuple[int, int, int], xi: ArrayLike, step: int, cells: ArrayLike
) -> tuple[NDArray[np.float64], int, NDArray[np.int64]]:
    """A surrogate query's ``xi`` (k,), step and flat cell indices, checked (InputError)."""
    x = np.asarray(xi, dtype=np.float64).reshape(-1)
    if x.shape != (k,) or not np.isfinite(x).all():
        raise InputError(f"xi must be {k} finite values, got {x.shape}")
    t = int(step)
    if not 0 <= t < shape[0]:
        raise InputError(f"step {t} is outside the database's 0..{shape[0] - 1}")
    c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
    return x, t, c[:, 0] * shape[2] + c[:, 1]


def _values_and_grads(
    coef: NDArray[np.float64], indices: NDArray[np.int64], xi0: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """PCE value (out,) and gradient (k, out) at xi0 for flat coefficients (P+1, out)."""
    k = indices.shape[1]
    deg = int(indices.max(initial=0))
    he = hermite_he(xi0, deg)  # (k, deg+1)
    # He_n' = n He_{n-1}
    dhe = np.zeros_like(he)
    for n in range(1, deg + 1):
        dhe[:, n] = n * he[:, n - 1]
    vals = he[np.arange(k)[None, :], indices]  # (P+1, k)
    psi = np.prod(vals, axis=1)
    grads = np.empty((k, indices.shape[0]))
    for q in range(k):
        part = vals.copy()
        part[:, q] = dhe[q, indices[:, q]]
        grads[q] = np.prod(part, axis=1)
    return psi @ coef, grads @ coef


def linear_model(db: CoefficientDatabase, xi0: ArrayLike | None = None) -> LinearModel:
    """Linearise the database's velocity PCEs at ``xi0`` (default: the prior mean).

    Raises
    ------
    InputError
        ``xi0`` of the wrong length or not finite.
    """
    k = len(db.priors)
    x0 = np.zeros(k) if xi0 is None else np.asarray(xi0, dtype=np.float64).reshape(-1)
    if x0.shape != (k,) or not np.isfinite(x0).all():
        raise InputError(f"linearisation point must be {k} finite values, got {x0.shape}")
    t, ny, nx = db.coef["vx"].shape[1:]
    norms = basis_norms(db.indices)
    v0 = np.empty((t, ny, nx, 2))
    jac = np.empty((t, ny, nx, 2, k))
    ms = np.zeros((t, ny, nx, 2))
    var = np.zeros((t, ny, nx, 2))
    for a, name in enumerate(("vx", "vy")):
        coef = db.coef[name].astype(np.float64).reshape(db.indices.shape[0], -1)
        val, grad = _values_and_grads(coef, db.indices, x0)
        v0[..., a] = val.reshape(t, ny, nx)
        jac[..., a, :] = np.moveaxis(grad.reshape(k, t, ny, nx), 0, -1)
        var[..., a] = (coef[1:] ** 2 * norms[1:, None]).sum(axis=0).reshape(t, ny, nx)
        ms[..., a] = coef[0].reshape(t, ny, nx) ** 2 + var[..., a]
    rel = np.zeros(t)
    for name in ("vx", "vy"):
        h = db.holdout.get(name)
        if h is not None:
            per = h.masked_per_step if h.masked_per_step is not None else h.per_step
            per = np.nan_to_num(np.asarray(per, dtype=np.float64), nan=0.0)
            rel = np.maximum(rel, per)
    if "vx" in db.error_maps and "vy" in db.error_maps:
        from scipy.ndimage import maximum_filter

        e2 = 0.5 * (
            db.error_maps["vx"].astype(np.float64) ** 2
            + db.error_maps["vy"].astype(np.float64) ** 2
        )
        sigma_model = np.sqrt(maximum_filter(e2, size=(1, 3, 3), mode="nearest"))
    else:
        sigma_model = rel[:, None, None] * np.sqrt(ms.mean(axis=-1))
    return LinearModel(xi0=x0, v0=v0, jac=jac, sigma_model=sigma_model, std_prior=np.sqrt(var))


def _depth_sigma(db: CoefficientDatabase) -> NDArray[np.float64] | None:
    """(T, ny, nx) the depth PCE's error standard deviation, m (None: no depth PCE).

    As for the velocities: the hold-out error map's largest value over the
    cell and its 8 neighbours, else the relative hold-out error per step times
    the cell's root-mean-square depth over the prior.
    """
    if "depth" not in db.coef:
        return None
    if "depth" in db.error_maps:
        from scipy.ndimage import maximum_filter

        e = db.error_maps["depth"].astype(np.float64)
        return np.asarray(maximum_filter(e, size=(1, 3, 3), mode="nearest"))
    coef = db.coef["depth"].astype(np.float64)
    norms = basis_norms(db.indices)
    ms = coef[0] ** 2 + (coef[1:] ** 2 * norms[1:, None, None, None]).sum(axis=0)
    h = db.holdout.get("depth")
    rel = np.zeros(coef.shape[1])
    if h is not None:
        per = h.masked_per_step if h.masked_per_step is not None else h.per_step
        rel = np.nan_to_num(np.asarray(per, dtype=np.float64), nan=0.0)
    return np.asarray(rel[:, None, None] * np.sqrt(ms))


class VelocitySurrogate:
    """The database's velocity (and depth) PCE evaluated only where it is needed.

    :func:`linear_model` linearises every cell and step; a planner or an
    estimator that re-linearises at each new estimate needs a few hundred
    cells at a time: :meth:`at` gives their velocities and Jacobians,
    :meth:`depth_at` the water depth's (when the database holds a depth PCE,
    :attr:`has_depth`).
    """

    def __init__(self, db: CoefficientDatabase) -> None:
        self.k = len(db.priors)
        self.indices = db.indices
        t, ny, nx = db.coef["vx"].shape[1:]
        self.shape = (int(t), int(ny), int(nx))
        p1 = db.indices.shape[0]
        self._coef = np.stack(
            [db.coef[v].astype(np.float64).reshape(p1, t, ny * nx) for v in ("vx", "vy")], axis=-1
        )  # (P+1, T, cells, 2)
        self.sigma_model = linear_model(db).sigma_model
        self._depth = (
            db.coef["depth"].astype(np.float64).reshape(p1, t, ny * nx)
            if "depth" in db.coef
            else None
        )
        #: (T, ny, nx) depth error standard deviation of the surrogate, m (None: no depth)
        self.depth_sigma = _depth_sigma(db)

    @property
    def has_depth(self) -> bool:
        """Whether the database holds a depth PCE (:meth:`depth_at`)."""
        return self._depth is not None

    def depth_at(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(h (n,), jac (n, k)) of the water depth at ``xi`` for the cells (n, 2) at ``step``, m.

        Raises
        ------
        InputError
            No depth PCE in the database, or a bad ``xi`` or ``step``.
        """
        if self._depth is None:
            raise InputError("this database has no depth PCE: depth rows need one")
        x, t, flat = self._where(xi, step, cells)
        val, grad = _values_and_grads(self._depth[:, t, flat], self.indices, x)
        return val, grad.T

    def depth_model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) surrogate depth error standard deviation at the cells, m."""
        if self.depth_sigma is None:
            raise InputError("this database has no depth PCE: depth rows need one")
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        return self.depth_sigma[int(step), c[:, 0], c[:, 1]]

    def _where(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], int, NDArray[np.int64]]:
        return _checked_query(self.k, self.shape, xi, step, cells)

    def at(
        self, xi: ArrayLike, step: int, cells: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(v (n, 2), jac (n, 2, k)) at ``xi`` for the cells (n, 2) at ``step``."""
        x, t, flat = self._where(xi, step, cells)
        coef = self._coef[:, t, flat, :].reshape(self._coef.shape[0], -1)  # (P+1, n*2)
        val, grad = _values_and_grads(coef, self.indices, x)
        n = len(flat)
        return val.reshape(n, 2), np.moveaxis(grad.reshape(self.k, n, 2), 0, -1)

    def model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) surrogate error standard deviation at the cells, m/s."""
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        return self.sigma_model[int(step), c[:, 0], c[:, 1]]
