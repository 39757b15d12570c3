"""Measurement designs: rows of the linear PCE model and their criteria.

A drifter dropped in cell (i, j) at step k and measured gives two rows of the
linear model of the velocities (eq. 5 of the PCE paper):

    vx = vx0(i, j, k) + c_x(i, j, k)^T alpha,  vy = vy0(i, j, k) + c_y(i, j, k)^T alpha.

Everything here works in the **normalised** parameters xi = (alpha - mu) /
sigma of the priors, so that criteria do not depend on parameter units:
a row c (physical units) becomes c * sigma. ``A`` stacks the rows of all
planned and past measurements, shape (m, k).

Criteria (smaller is better, all of them):

``paper``
    The PCE paper's eq. 9: the norm of (A^T A)^-1 A^T (b_max - b_min), with
    b_max - b_min = 2 delta per measurement (the error bounds). Taken
    literally it is a signed sum: terms of opposite sign cancel, so designs
    can score well while leaving the estimate uncertain.
``a_opt``
    trace((A^T W A + Lambda0)^-1): the summed variance of the estimate (W the
    measurement weights 1/sigma_e^2, Lambda0 the prior information).
``d_opt``
    -log det(A^T W A + Lambda0): the log-volume of the confidence ellipsoid.
``e_opt``
    1 / lambda_min(A^T W A + Lambda0): the variance along the worst direction.
``interval``
    The summed widths of the set-membership polytope {xi : |A xi - y| <= delta}
    intersected with the prior box (independent of y; 2 k linear programs).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import InputError

__all__ = ["CRITERIA", "Criterion", "criterion", "information"]

Criterion = Literal["paper", "a_opt", "d_opt", "e_opt", "interval"]
CRITERIA: tuple[str, ...] = ("paper", "a_opt", "d_opt", "e_opt", "interval")


def _as_rows(a: ArrayLike) -> NDArray[np.float64]:
    arr = np.atleast_2d(np.asarray(a, dtype=np.float64))
    if arr.ndim != 2:
        raise InputError(f"design rows must be a 2-D (m, k) array, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError("design rows contain NaN or inf (a database with holes?)")
    return arr


def information(
    a: ArrayLike, sigma_e: ArrayLike, prior_info: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Fisher information A^T W A (+ prior information), shape (k, k).

    ``sigma_e``: standard deviation of each row's error, scalar or (m,), in
    the measurement's units (m/s); ``prior_info``: (k, k), e.g. the identity
    for the normalised priors.
    """
    rows = _as_rows(a)
    s = np.broadcast_to(np.asarray(sigma_e, dtype=np.float64), (rows.shape[0],))
    if not (s > 0).all():
        raise InputError("measurement errors must be > 0")
    f = rows.T @ (rows / (s * s)[:, None])
    if prior_info is not None:
        f = f + np.asarray(prior_info, dtype=np.float64)
    return f


def _paper(rows: NDArray[np.float64], delta: NDArray[np.float64]) -> float:
    ata = rows.T @ rows
    try:
        sol = np.linalg.solve(ata, rows.T @ (2.0 * delta))
    except np.linalg.LinAlgError:
        return float("inf")
    if np.linalg.cond(ata) > 1e12:
        return float("inf")
    return float(np.linalg.norm(sol))


def _interval(rows: NDArray[np.float64], delta: NDArray[np.float64], box: float) -> float:
    from scipy.optimize import linprog

    k = rows.shape[1]
    a_ub = np.vstack([rows, -rows])
    b_ub = np.concatenate([delta, delta])
    bounds = [(-box, box)] * k
    total = 0.0
    for p in range(k):
        c = np.zeros(k)
        c[p] = -1.0
        res = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
        if res.status != 0:
            return float("inf")
        total += 2.0 * float(-res.fun)  # the polytope is symmetric about 0
    return total


def criterion(
    name: Criterion | str,
    a: ArrayLike,
    *,
    sigma_e: ArrayLike = 1.0,
    delta: ArrayLike | None = None,
    prior_info: ArrayLike | None = None,
    box: float = 4.0,
) -> float:
    """Value of a design criterion (smaller is better); ``inf`` if undefined.

    Parameters
    ----------
    name : {"paper", "a_opt", "d_opt", "e_opt", "interval"}
    a : array_like, shape (m, k)
        Rows in normalised parameters.
    sigma_e : float or (m,)
        Measurement error standard deviations (a_opt, d_opt, e_opt).
    delta : float or (m,), optional
        Error bounds (paper, interval); defaults to ``sqrt(3) sigma_e`` (the
        bound of a uniform error with that standard deviation).
    prior_info : (k, k), optional
        Prior information added to A^T W A (a_opt, d_opt, e_opt); with it
        every design has a finite value.
    box : float
        Prior box |xi| <= box for the interval criterion (prior sigmas).
    """
    rows = _as_rows(a)
    m = rows.shape[0]
    d = (
        np.broadcast_to(np.sqrt(3.0) * np.asarray(sigma_e, dtype=np.float64), (m,))
        if delta is None
        else np.broadcast_to(np.asarray(delta, dtype=np.float64), (m,))
    )
    if name == "paper":
        return _paper(rows, np.asarray(d, dtype=np.float64))
    if name == "interval":
        return _interval(rows, np.asarray(d, dtype=np.float64), box)
    fns: dict[str, Callable[[NDArray[np.float64]], float]] = {
        "a_opt": lambda f: float(np.trace(np.linalg.inv(f))),
        "d_opt": lambda f: float(-np.linalg.slogdet(f)[1]),
        "e_opt": lambda f: float(1.0 / np.linalg.eigvalsh(f)[0]),
    }
    if name not in fns:
        raise InputError(f"unknown criterion {name!r}; choose one of {', '.join(CRITERIA)}")
    f = information(rows, sigma_e, prior_info)
    sign, _ = np.linalg.slogdet(f)
    if sign <= 0 or np.linalg.cond(f) > 1e12:
        return float("inf")
    return fns[name](f)
