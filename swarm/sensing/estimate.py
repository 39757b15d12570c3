"""Inverse modelling: the flood parameters from drifter velocity measurements.

Works in normalised parameters xi = (alpha - mu) / sigma (see
:mod:`swarm.sensing.design`). Measurements y (m/s) relate to xi through the
linear PCE rows: y = v0 + A xi + e.

- :func:`least_squares`: the weighted least-squares estimate and its
  covariance. Each row's error variance is the instrument's plus the PCE's
  own error at that cell and step (from the database's hold-out check), so
  a surrogate that is poor at the wet/dry edge counts for less there. When
  A^T W A is singular or ill-conditioned (fewer independent rows than
  parameters, collinear rows), it falls back to the Bayesian estimate with
  the prior N(0, I), flagged ``regularised``; so does ``prior=True``.
- :func:`set_membership`: the exact bounds of each parameter over the
  polytope {xi : |y - v0 - A xi| <= delta} (eq. 8 of the PCE paper),
  intersected with a prior box: one linear program per bound (HiGHS). If the
  measurements are inconsistent with the bounds (empty polytope: an outlier,
  or errors larger than assumed), the bounds are inflated by the smallest
  common factor that makes the set non-empty, and the factor is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError

__all__ = ["INCONSISTENT_MARGIN", "Estimate", "MembershipBounds", "least_squares", "set_membership"]

_COND_MAX = 1e10


@dataclass(frozen=True)
class Estimate:
    """A parameter estimate in normalised units (prior standard deviations).

    Attributes
    ----------
    xi : ndarray (k,)
    cov : ndarray (k, k)
    regularised : bool
        True when the prior N(0, I) was added (requested, or the design alone
        could not determine every parameter).
    condition : float
        Condition number of A^T W A (inf when singular).
    """

    xi: NDArray[np.float64]
    cov: NDArray[np.float64]
    regularised: bool
    condition: float

    def physical(
        self, mean: ArrayLike, std: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(alpha, covariance) in physical units for priors (mean, std)."""
        s = np.asarray(std, dtype=np.float64)
        return np.asarray(mean, dtype=np.float64) + s * self.xi, self.cov * np.outer(s, s)


@dataclass(frozen=True)
class MembershipBounds:
    """Set-membership interval of each parameter (normalised units).

    ``inflation`` is 1 when the measurements fit their bounds, otherwise the
    factor the bounds were widened by (flagged: an outlier or too optimistic
    error bounds): :data:`INCONSISTENT_MARGIN` times the least factor that
    makes the set non-empty, since at that least factor the set is a single
    point, whose "interval" would claim a certainty the data do not have.
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    inflation: float

    @property
    def width(self) -> NDArray[np.float64]:
        """upper - lower, per parameter."""
        return self.upper - self.lower


def _check(a: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    rows = np.atleast_2d(np.asarray(a, dtype=np.float64))
    obs = np.asarray(y, dtype=np.float64).reshape(-1)
    if rows.ndim != 2 or rows.shape[0] != obs.shape[0]:
        raise InputError(f"rows {rows.shape} and measurements {obs.shape} do not match")
    if not (np.isfinite(rows).all() and np.isfinite(obs).all()):
        raise InputError("rows or measurements contain NaN or inf")
    return rows, obs


def least_squares(
    a: ArrayLike, y: ArrayLike, sigma_e: ArrayLike, *, prior: bool = False
) -> Estimate:
    """Weighted least squares of y = A xi + e (``y`` already minus v0).

    ``sigma_e``: error standard deviation per row (or one for all), m/s.
    """
    rows, obs = _check(a, y)
    s = np.broadcast_to(np.asarray(sigma_e, dtype=np.float64), obs.shape)
    if not (s > 0).all():
        raise InputError("measurement errors must be > 0")
    w = 1.0 / (s * s)
    f = rows.T @ (rows * w[:, None])
    b = rows.T @ (obs * w)
    k = rows.shape[1]
    cond = float(np.linalg.cond(f)) if rows.shape[0] > 0 else float("inf")
    regularised = prior or not np.isfinite(cond) or cond > _COND_MAX
    if regularised:
        f = f + np.eye(k)
    cov = np.linalg.inv(f)
    return Estimate(
        xi=cov @ b, cov=0.5 * (cov + cov.T), regularised=bool(regularised), condition=cond
    )


#: Inconsistent bounds are widened to this multiple of the least consistent inflation.
INCONSISTENT_MARGIN = 1.25


def set_membership(
    a: ArrayLike, y: ArrayLike, delta: ArrayLike, *, box: float = 4.0
) -> MembershipBounds:
    """Exact parameter bounds for bounded errors |y - A xi| <= delta (and |xi| <= box)."""
    from scipy.optimize import linprog

    rows, obs = _check(a, y)
    d = np.broadcast_to(np.asarray(delta, dtype=np.float64), obs.shape).copy()
    if not (d > 0).all():
        raise InputError("error bounds must be > 0")
    k = rows.shape[1]
    # smallest t >= 0 with |y - A xi| <= t delta: variables (xi, t)
    a_ub = np.block([[rows, -d[:, None]], [-rows, -d[:, None]]])
    b_ub = np.concatenate([obs, -obs])
    c = np.zeros(k + 1)
    c[-1] = 1.0
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=[(-box, box)] * k + [(0, None)], method="highs")
    if res.status != 0:
        raise InputError(f"set-membership feasibility LP failed: {res.message}")
    t_min = float(res.x[-1])
    inflation = 1.0 if t_min <= 1.0 else t_min * INCONSISTENT_MARGIN
    d = d * inflation
    a_ub = np.vstack([rows, -rows])
    b_ub = np.concatenate([obs + d, d - obs])
    lower = np.empty(k)
    upper = np.empty(k)
    for p in range(k):
        for sign, outv in ((1.0, lower), (-1.0, upper)):
            cp = np.zeros(k)
            cp[p] = sign
            r = linprog(cp, A_ub=a_ub, b_ub=b_ub, bounds=[(-box, box)] * k, method="highs")
            if r.status != 0:
                raise InputError(f"set-membership bound LP failed: {r.message}")
            outv[p] = sign * float(r.fun)
    return MembershipBounds(lower=lower, upper=upper, inflation=inflation)
