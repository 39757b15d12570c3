"""Geodesic paths: backtracking down the cost field with sub-cell accuracy.

A path is a polyline of continuous (row, col) cell indices (integer = cell
centre), from a start point down the cost field of a source to that source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.errors import GeodesicError, InputError
from swarm.geodesic import _path_kernels

__all__ = ["GeodesicPath", "geodesic_path", "path_cost", "straight_path"]


@dataclass(frozen=True)
class GeodesicPath:
    """A polyline and its integrals.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
        (row, col) continuous cell indices, from start to end.
    length_m : float
        Euclidean length of the polyline in metres.
    cost : float
        Cost integrated along the polyline (cost x metres), or NaN when no
        cost map was given.
    """

    points: NDArray[np.float64]
    length_m: float
    cost: float

    def reversed(self) -> GeodesicPath:
        """The same path walked from its end to its start."""
        return GeodesicPath(self.points[::-1].copy(), self.length_m, self.cost)


def path_cost(
    cost: NDArray[np.float64], spacing: tuple[float, float], points: ArrayLike, sub: float = 0.05
) -> tuple[float, float]:
    """Cost integrated along a polyline, and its length in metres.

    Parameters
    ----------
    cost : ndarray, shape (rows, cols)
        Cost per metre of each cell.
    spacing : (hx, hy)
        Metres between columns and rows.
    points : array_like, shape (n, 2)
        (row, col) polyline.
    sub : float
        Integration piece length, in cells.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    c, length = _path_kernels.polyline_cost(
        np.ascontiguousarray(cost, dtype=np.float64), float(spacing[0]), float(spacing[1]), pts, sub
    )
    return float(c), float(length)


def geodesic_path(
    u: NDArray[np.float64],
    spacing: tuple[float, float],
    start: ArrayLike,
    source: ArrayLike,
    *,
    cost: NDArray[np.float64] | None = None,
    step_cells: float = 0.5,
    n_dirs: int = 72,
    refine: bool = True,
) -> GeodesicPath:
    """Backtrack the geodesic from ``start`` to the source of field ``u``.

    Parameters
    ----------
    u : ndarray, shape (rows, cols)
        Cost field of one source (from :func:`swarm.geodesic.solve_eikonal`).
    spacing : (hx, hy)
        Metres between columns and rows.
    start : (row, col)
        Where the path starts (continuous cell indices).
    source : (row, col)
        The source of ``u``: where the path ends.
    cost : ndarray, optional
        The cost map ``u`` was computed on: the walk takes, at every step, the
        direction that minimises the interpolated ``u`` plus the step's cost
        over this map, and the path's cost is integrated over it. Without it
        the walk assumes unit cost (right only for a constant-cost field) and
        ``cost`` of the result is NaN.
    step_cells : float
        Step length, in cells of the smaller spacing.
    n_dirs : int
        Directions tried per step (72: every 5 degrees).
    refine : bool
        Pull the walked polyline tight over the cost map (drop vertices that do
        not lower the cost, nudge the others): over piecewise-constant costs
        geodesics are straight between interfaces, and the result has far fewer
        vertices. Needs ``cost``.

    Raises
    ------
    InputError
        Start outside the grid or not reached by the field.
    GeodesicError
        The walk did not reach the source.
    """
    uu = np.ascontiguousarray(u, dtype=np.float64)
    ny, nx = uu.shape
    r0, c0 = (float(v) for v in np.asarray(start, dtype=np.float64))
    rs, cs = (float(v) for v in np.asarray(source, dtype=np.float64))
    if not (0.0 <= r0 <= ny - 1 and 0.0 <= c0 <= nx - 1):
        raise InputError(f"path start (row {r0:g}, col {c0:g}) is outside the {ny}x{nx} grid")
    if not np.isfinite(uu[int(np.floor(r0 + 0.5)), int(np.floor(c0 + 0.5))]):
        raise InputError(f"path start (row {r0:g}, col {c0:g}) is not reachable from the source")
    hx, hy = float(spacing[0]), float(spacing[1])
    walk_cost = np.ones_like(uu) if cost is None else np.ascontiguousarray(cost, dtype=np.float64)
    if walk_cost.shape != uu.shape:
        raise InputError(f"cost map shape {walk_cost.shape} differs from the field's {uu.shape}")
    max_points = int(8 * (ny + nx) / step_cells) + 16
    buf = np.empty((max_points, 2), dtype=np.float64)
    n = _path_kernels.backtrack(
        uu, walk_cost, hx, hy, r0, c0, rs, cs, step_cells, n_dirs, max_points, buf
    )
    if n == -1:
        raise GeodesicError("geodesic backtracking did not reach the source")
    if n < -1:
        last = buf[-n - 3]
        gap = np.hypot((last[1] - cs) * hx, (last[0] - rs) * hy)
        raise GeodesicError(
            f"geodesic backtracking stopped {gap:.1f} m short of the source "
            f"(local minimum of the field at row {last[0]:.1f}, col {last[1]:.1f})"
        )
    pts = buf[:n].copy()
    if refine and cost is not None and len(pts) > 2:
        pts = _path_kernels.refine_polyline(walk_cost, hx, hy, pts, 8, 0.5)
    if cost is not None:
        c, length = path_cost(cost, (hx, hy), pts)
    else:
        d = np.diff(pts, axis=0)
        length = float(np.hypot(d[:, 1] * hx, d[:, 0] * hy).sum())
        c = float("nan")
    return GeodesicPath(pts, length, c)


def straight_path(
    start: ArrayLike,
    end: ArrayLike,
    spacing: tuple[float, float],
    *,
    cost: NDArray[np.float64] | None = None,
) -> GeodesicPath:
    """The straight segment from ``start`` to ``end`` (the discrete-TSP leg)."""
    pts = np.array([np.asarray(start, float), np.asarray(end, float)], dtype=np.float64)
    hx, hy = float(spacing[0]), float(spacing[1])
    length = float(np.hypot((pts[1, 1] - pts[0, 1]) * hx, (pts[1, 0] - pts[0, 0]) * hy))
    c = path_cost(cost, (hx, hy), pts)[0] if cost is not None else float("nan")
    return GeodesicPath(pts, length, c)
