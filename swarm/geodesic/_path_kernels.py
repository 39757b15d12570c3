"""numba kernels for geodesic backtracking and path integrals (private).

Frame: a point is (row, col) in continuous cell indices, where the integer
(i, j) is the centre of cell (i, j); metric positions are (col * hx, row * hy).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_INF = np.inf


@njit(cache=True, inline="always")
def _cell_grad(u: np.ndarray, i: int, j: int, hx: float, hy: float) -> tuple[float, float]:
    """Upwind gradient of ``u`` at cell (i, j): (du/dx, du/dy), per metre.

    Each component is taken towards the neighbour with the smaller ``u`` when
    that neighbour is lower than the cell (the side the front came from), and
    is zero otherwise.
    """
    ny, nx = u.shape
    uc = u[i, j]
    gx = 0.0
    a = _INF
    sgn = 0.0
    if j > 0 and u[i, j - 1] < a:
        a = u[i, j - 1]
        sgn = 1.0
    if j < nx - 1 and u[i, j + 1] < a:
        a = u[i, j + 1]
        sgn = -1.0
    if a < uc and uc < _INF:
        gx = sgn * (uc - a) / hx
    gy = 0.0
    b = _INF
    sgn = 0.0
    if i > 0 and u[i - 1, j] < b:
        b = u[i - 1, j]
        sgn = 1.0
    if i < ny - 1 and u[i + 1, j] < b:
        b = u[i + 1, j]
        sgn = -1.0
    if b < uc and uc < _INF:
        gy = sgn * (uc - b) / hy
    return gx, gy


@njit(cache=True)
def _grad_at(u: np.ndarray, r: float, c: float, hx: float, hy: float) -> tuple[float, float]:
    """Bilinear interpolation of the cell upwind gradients at (r, c).

    Cells with infinite ``u`` (forbidden or unreached) are left out of the
    interpolation and the weights renormalised.
    """
    ny, nx = u.shape
    i0 = int(np.floor(r))
    j0 = int(np.floor(c))
    fr = r - i0
    fc = c - j0
    gx = 0.0
    gy = 0.0
    wsum = 0.0
    for di in range(2):
        ii = i0 + di
        if ii < 0 or ii >= ny:
            continue
        wr = fr if di == 1 else 1.0 - fr
        for dj in range(2):
            jj = j0 + dj
            if jj < 0 or jj >= nx:
                continue
            if u[ii, jj] == _INF:
                continue
            w = wr * (fc if dj == 1 else 1.0 - fc)
            if w <= 0.0:
                continue
            ax, ay = _cell_grad(u, ii, jj, hx, hy)
            gx += w * ax
            gy += w * ay
            wsum += w
    if wsum > 0.0:
        gx /= wsum
        gy /= wsum
    return gx, gy


@njit(cache=True)
def backtrack(
    u: np.ndarray,
    hx: float,
    hy: float,
    r_start: float,
    c_start: float,
    r_src: float,
    c_src: float,
    step_cells: float,
    max_points: int,
    out: np.ndarray,
) -> int:
    """Follow ``-grad u`` from (r_start, c_start) down to the source.

    Heun (RK2) steps of ``step_cells`` (in units of the smaller spacing) along
    the normalised interpolated upwind gradient. Where the interpolated
    gradient vanishes or would climb, or would enter an unreached cell, the
    step goes to the centre of the lowest of the 8 neighbouring cells instead
    (discrete descent), so the walk always terminates. Stops within one cell
    of the source and appends the source itself.

    Writes (row, col) points into ``out`` (max_points, 2); returns the number
    written, or -1 if ``max_points`` was not enough.
    """
    ny, nx = u.shape
    hmin = min(hx, hy)
    ds = step_cells * hmin
    r = r_start
    c = c_start
    n = 0
    out[n, 0] = r
    out[n, 1] = c
    n += 1
    while True:
        dxs = (c - c_src) * hx
        dys = (r - r_src) * hy
        if dxs * dxs + dys * dys <= (1.0 * hmin) ** 2:
            break
        if n >= max_points - 1:
            return -1
        ic = min(max(int(np.floor(r + 0.5)), 0), ny - 1)
        jc = min(max(int(np.floor(c + 0.5)), 0), nx - 1)
        gx, gy = _grad_at(u, r, c, hx, hy)
        g = np.sqrt(gx * gx + gy * gy)
        moved = False
        if g > 0.0:
            # predictor
            rm = r - ds * gy / g / hy
            cm = c - ds * gx / g / hx
            rm = min(max(rm, 0.0), ny - 1.0)
            cm = min(max(cm, 0.0), nx - 1.0)
            gx2, gy2 = _grad_at(u, rm, cm, hx, hy)
            gxa = 0.5 * (gx + gx2)
            gya = 0.5 * (gy + gy2)
            ga = np.sqrt(gxa * gxa + gya * gya)
            if ga > 0.0:
                rn = min(max(r - ds * gya / ga / hy, 0.0), ny - 1.0)
                cn = min(max(c - ds * gxa / ga / hx, 0.0), nx - 1.0)
                inn = min(max(int(np.floor(rn + 0.5)), 0), ny - 1)
                jnn = min(max(int(np.floor(cn + 0.5)), 0), nx - 1)
                # accept when the new cell is reached and not higher than
                # the current one (a descent across cells)
                if u[inn, jnn] < _INF and u[inn, jnn] <= u[ic, jc] + 1e-12:
                    r = rn
                    c = cn
                    moved = True
        if not moved:
            best = u[ic, jc]
            bi = -1
            bj = -1
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    if di == 0 and dj == 0:
                        continue
                    ii = ic + di
                    jj = jc + dj
                    if ii < 0 or ii >= ny or jj < 0 or jj >= nx:
                        continue
                    if u[ii, jj] < best:
                        best = u[ii, jj]
                        bi = ii
                        bj = jj
            if bi < 0:
                # local minimum that is not the source: stop here
                break
            r = float(bi)
            c = float(bj)
        out[n, 0] = r
        out[n, 1] = c
        n += 1
    out[n, 0] = r_src
    out[n, 1] = c_src
    n += 1
    return n


@njit(cache=True)
def polyline_cost(
    s: np.ndarray, hx: float, hy: float, pts: np.ndarray, sub: float
) -> tuple[float, float]:
    """Integral of the cell-wise cost along a polyline, and its length (m).

    Each segment is split into pieces no longer than ``sub`` cells and the
    cost of the cell under each piece's midpoint is used: the piecewise
    constant integral to within ``sub`` of a cell per cost interface.
    """
    ny, nx = s.shape
    cost = 0.0
    length = 0.0
    for k in range(pts.shape[0] - 1):
        r0 = pts[k, 0]
        c0 = pts[k, 1]
        r1 = pts[k + 1, 0]
        c1 = pts[k + 1, 1]
        seg = np.sqrt(((c1 - c0) * hx) ** 2 + ((r1 - r0) * hy) ** 2)
        if seg == 0.0:
            continue
        cells = max(abs(r1 - r0), abs(c1 - c0))
        m = max(int(np.ceil(cells / sub)), 1)
        piece = seg / m
        for q in range(m):
            t = (q + 0.5) / m
            i = min(max(int(np.floor(r0 + t * (r1 - r0) + 0.5)), 0), ny - 1)
            j = min(max(int(np.floor(c0 + t * (c1 - c0) + 0.5)), 0), nx - 1)
            cost += s[i, j] * piece
        length += seg
    return cost, length


@njit(cache=True)
def mark_cells(pts: np.ndarray, footprint: int, sub: float, mask: np.ndarray) -> None:
    """Mark every cell within the footprint of the polyline, in place.

    ``footprint`` is the camera footprint's side in cells (odd sizes centre
    on the path cell; 1 = the cells the path passes over). Segments are
    sampled every ``sub`` cells.
    """
    ny, nx = mask.shape
    lo = -((footprint - 1) // 2)
    hi = footprint // 2
    for k in range(pts.shape[0]):
        kk = min(k + 1, pts.shape[0] - 1)
        r0 = pts[k, 0]
        c0 = pts[k, 1]
        r1 = pts[kk, 0]
        c1 = pts[kk, 1]
        cells = max(abs(r1 - r0), abs(c1 - c0))
        m = max(int(np.ceil(cells / sub)), 1)
        for q in range(m + 1):
            t = q / m
            i = int(np.floor(r0 + t * (r1 - r0) + 0.5))
            j = int(np.floor(c0 + t * (c1 - c0) + 0.5))
            for di in range(lo, hi + 1):
                ii = i + di
                if ii < 0 or ii >= ny:
                    continue
                for dj in range(lo, hi + 1):
                    jj = j + dj
                    if 0 <= jj < nx:
                        mask[ii, jj] = True
