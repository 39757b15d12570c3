"""Fast-sweeping Eikonal solver: geodesic cost fields from point sources.

Solves ``|grad u| = s(x)``, ``u(x0) = 0`` on a raster of cell centres, where
``s`` is the cost per metre (slowness) of each cell and ``inf`` marks
forbidden cells. ``u`` is the least cost of a path from the source to each
cell centre (cost units x metres); unreachable and forbidden cells are
``inf``.

Two modes (see :mod:`swarm.geodesic._kernels` for the numerics):

``"fast"``
    Plain first-order Godunov fast sweeping (Zhao 2005), the scheme the
    coverage paper uses.
``"accurate"`` (default)
    Exact initialisation around the source, a first-order 8-neighbour update
    that charges each step with the cells it crosses (so water that is a chain
    of corner-touching cells stays connected), and second-order one-sided
    stencils where the cost is uniform.

Many sources are solved at once in parallel threads (one source per thread).
The local updates are scalar numba functions (``_godunov``, ``_update8``,
``_second``) called by one locking sweep driver (``_sweep``); a new cost model
(e.g. direction-dependent) is a further local update plugged into the driver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import GeodesicError, InputError
from swarm.geodesic import _kernels

__all__ = ["EikonalResult", "Mode", "directional_metric", "solve_eikonal"]

Mode = Literal["fast", "accurate", "metric"]


@dataclass(frozen=True)
class EikonalResult:
    """Cost fields and convergence figures.

    Attributes
    ----------
    u : ndarray, shape (n_sources, rows, cols), float64
        Geodesic cost from each source to each cell centre (cost x metres);
        ``inf`` where unreachable or forbidden.
    sources : ndarray, shape (n_sources, 2)
        Source positions as continuous (row, col) cell indices.
    rounds : ndarray, shape (n_sources,), float
        Sweeps done divided by 4 (one round = the four sweep orderings).
    converged : ndarray, shape (n_sources,), bool
        True when the last sweep changed no cell by more than the tolerance.
    residual : ndarray, shape (n_sources,)
        Largest change of any cell in the last sweep (cost x metres); 0 when
        converged.
    updates : ndarray, shape (n_sources,), int
        Local updates computed (work measure).
    spacing : tuple of float
        (hx, hy): metres between columns and between rows.
    mode : str
    """

    u: NDArray[np.float64]
    sources: NDArray[np.float64]
    rounds: NDArray[np.float64]
    converged: NDArray[np.bool_]
    residual: NDArray[np.float64]
    updates: NDArray[np.int64]
    spacing: tuple[float, float]
    mode: str


def _check_cost(cost: ArrayLike) -> NDArray[np.float64]:
    s = np.ascontiguousarray(cost, dtype=np.float64)
    if s.ndim != 2:
        raise InputError(f"cost map must be 2-D, got shape {s.shape}")
    if s.shape[0] < 2 or s.shape[1] < 2:
        raise InputError(f"cost map must be at least 2x2 cells, got {s.shape}")
    if np.isnan(s).any():
        raise InputError("cost map contains NaN; mark forbidden cells with inf")
    if (s <= 0).any():
        raise InputError("cost map must be > 0 everywhere (inf = forbidden)")
    return s


def _check_metric(metric: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.float64]:
    """Validated, padded cost-tensor array for the kernels."""
    if metric is None:
        raise InputError("mode='metric' needs a metric (rows, cols, 3) array")
    g = np.asarray(metric, dtype=np.float64)
    if g.shape != (*shape, 3):
        raise InputError(f"metric must have shape {(*shape, 3)}, got {g.shape}")
    if not np.isfinite(g).all():
        raise InputError("metric contains NaN or inf; mark forbidden cells in the cost map")
    gxx, gxy, gyy = g[..., 0], g[..., 1], g[..., 2]
    if not ((gxx > 0) & (gxx * gyy - gxy * gxy > 0)).all():
        raise InputError("metric must be positive definite in every cell (gxx > 0, det > 0)")
    p = _kernels.PAD
    gp = np.zeros((shape[0] + 2 * p, shape[1] + 2 * p, 3))
    gp[p : p + shape[0], p : p + shape[1]] = g
    return gp


def directional_metric(cost: ArrayLike, theta: ArrayLike, along: ArrayLike) -> NDArray[np.float64]:
    """Cost tensors that make travel along a direction cheaper.

    Parameters
    ----------
    cost : array_like, shape (rows, cols)
        Isotropic cost per metre (as for the other modes; inf cells should be
        replaced by any finite value here and stay inf in the cost map).
    theta : array_like, shape (rows, cols) or scalar
        Preferred direction, radians from the +x (column) axis towards +y
        (rows), e.g. a watercourse's local direction.
    along : array_like, shape (rows, cols) or scalar
        Factor (> 0) on the cost along ``theta``; across it stays ``cost``.

    Returns
    -------
    ndarray, shape (rows, cols, 3)
        (g_xx, g_xy, g_yy) = cost^2 (along^2 e e^T + (I - e e^T)), e = (cos, sin).
    """
    s = np.asarray(cost, dtype=np.float64)
    th = np.broadcast_to(np.asarray(theta, dtype=np.float64), s.shape)
    f = np.broadcast_to(np.asarray(along, dtype=np.float64), s.shape)
    if not (f > 0).all():
        raise InputError("along factor must be > 0")
    ex, ey = np.cos(th), np.sin(th)
    k = f * f - 1.0
    s2 = s * s
    return np.stack([s2 * (1.0 + k * ex * ex), s2 * k * ex * ey, s2 * (1.0 + k * ey * ey)], axis=-1)


def solve_eikonal(
    cost: ArrayLike,
    sources: ArrayLike,
    *,
    spacing: tuple[float, float] = (1.0, 1.0),
    mode: Mode = "accurate",
    init_radius_cells: float = 10.0,
    max_rounds: float = 2000.0,
    tol: float = 1e-9,
    block: int = 16,
    metric: ArrayLike | None = None,
) -> EikonalResult:
    """Geodesic cost fields from point sources by fast sweeping.

    Parameters
    ----------
    cost : array_like, shape (rows, cols)
        Cost per metre of each cell, > 0; ``inf`` = forbidden.
    sources : array_like, shape (n, 2) or (2,)
        Source positions as (row, col) continuous cell indices (integer =
        cell centre). Must lie inside the grid, on a permitted cell.
    spacing : (hx, hy)
        Metres between column centres and between row centres.
    mode : {"accurate", "fast", "metric"}
        ``"metric"``: anisotropic cost from ``metric``; ``cost`` then only
        marks forbidden cells (``inf``).
    init_radius_cells : float
        Largest radius (cells) of the exact initialisation disc in
        ``"accurate"`` mode; the disc shrinks to stay inside the source's
        region of uniform cost.
    max_rounds : float
        Work budget, in rounds of four full-grid sweeps (cell updates up to
        ``4 * max_rounds * rows * cols``).
    tol : float
        Relative change below which a cell counts as unchanged.
    block : int
        Side (cells) of the blocks of the heap-cell ordering; a block at least
        as large as the grid gives plain locking fast sweeping.
    metric : array_like, shape (rows, cols, 3), optional
        Cost tensor per cell, (g_xx, g_xy, g_yy) in (cost per metre)^2 with x
        along columns and y along rows: a step along the unit vector v costs
        ``sqrt(v^T G v)`` per metre. Symmetric positive definite; required by
        (and only used in) ``mode="metric"``. See :func:`directional_metric`.

    Returns
    -------
    EikonalResult

    Raises
    ------
    InputError
        Bad cost map, spacing or source.
    GeodesicError
        A source did not converge within ``max_rounds``.
    """
    s = _check_cost(cost)
    src = np.atleast_2d(np.asarray(sources, dtype=np.float64))
    if src.ndim != 2 or src.shape[1] != 2 or src.shape[0] < 1:
        raise InputError(f"sources must have shape (n, 2), got {np.shape(sources)}")
    hx, hy = (float(spacing[0]), float(spacing[1]))
    if not (hx > 0 and hy > 0 and np.isfinite(hx) and np.isfinite(hy)):
        raise InputError(f"spacing must be two positive finite numbers, got {spacing}")
    if block < 1:
        raise InputError(f"block must be >= 1 cell, got {block}")
    if mode not in ("fast", "accurate", "metric"):
        raise InputError(f"mode must be 'fast', 'accurate' or 'metric', got {mode!r}")
    ny, nx = s.shape
    gp = np.zeros((1, 1, 3))
    if mode == "metric":
        gp = _check_metric(metric, (ny, nx))
    elif metric is not None:
        raise InputError("a metric is only used with mode='metric'")
    for k, (r, c) in enumerate(src):
        if not (0.0 <= r <= ny - 1 and 0.0 <= c <= nx - 1):
            raise InputError(f"source {k} at (row {r:g}, col {c:g}) is outside the {ny}x{nx} grid")
        if not np.isfinite(s[int(np.floor(r + 0.5)), int(np.floor(c + 0.5))]):
            raise InputError(f"source {k} at (row {r:g}, col {c:g}) is on a forbidden cell")
    accurate = mode == "accurate"
    kmode = {"fast": _kernels.MODE_FAST, "accurate": _kernels.MODE_ACCURATE}.get(
        mode, _kernels.MODE_METRIC
    )
    radius = (init_radius_cells if accurate else 0.0) * min(hx, hy)
    xy = np.ascontiguousarray(np.column_stack([src[:, 1] * hx, src[:, 0] * hy]))
    out = np.empty((src.shape[0], ny, nx), dtype=np.float64)
    stats = np.zeros((src.shape[0], 4), dtype=np.float64)
    max_updates = int(4.0 * max_rounds * ny * nx)
    sp = _kernels.pad_cost(s)
    uni = _kernels.uniform_mask(sp) if accurate else np.zeros((1, 1), dtype=np.bool_)
    args = (kmode, radius, int(block), max_updates, tol)
    if src.shape[0] == 1:
        _kernels.solve_one(sp, uni, gp, hx, hy, xy[0, 0], xy[0, 1], *args, out[0], stats[0])
    else:
        _kernels.solve_many(sp, uni, gp, hx, hy, xy, *args, out, stats)
    converged = stats[:, 1] > 0.5
    if not converged.all():
        bad = int(np.flatnonzero(~converged)[0])
        raise GeodesicError(
            f"fast sweeping did not converge for source {bad} within {max_rounds} rounds "
            f"(last change {stats[bad, 2]:.3g})"
        )
    return EikonalResult(
        u=out,
        sources=src,
        rounds=stats[:, 0] / 4.0,
        converged=converged,
        residual=stats[:, 2],
        updates=stats[:, 3].astype(np.int64),
        spacing=(hx, hy),
        mode=mode,
    )
