"""numba kernels of the fast-sweeping Eikonal solver (private).

Every kernel solves ``|grad u| = s(x)`` on a regular grid of cell centres, with
``s`` the slowness (cost per metre, ``inf`` = forbidden), ``hx`` the spacing
between columns and ``hy`` between rows (metres), and ``u`` the geodesic cost
from a point source. Row index ``i`` grows southwards (raster order), column
index ``j`` eastwards; only the spacings matter here.

Two modes:

- plain (``accurate=False``): the first-order Godunov upwind update of Zhao
  (2005), the scheme the coverage paper uses (through Kao, Osher and Qian's
  sweeping); identical to first-order fast marching at convergence.
- accurate: (1) exact initialisation ``u = s0 |x - x0|`` in a disc around the
  source when the disc has uniform cost (removes the ``h log h`` source
  error); (2) link-averaged slowness: the cost is piecewise constant on cells,
  so a step from a neighbour's centre to this cell's centre runs half in each
  (plain upwinding puts every interface a half cell off, towards the cell
  being updated); (3) second-order one-sided differences (as order-2 fast
  marching) wherever the two upwind cells and this one have the same cost,
  first order across cost jumps, iterated on the converged first-order field.

Sweeping uses the locking of Bak, McLaughlin and Renzi (2010): a cell is only
recomputed when one of its neighbours decreased since it was last computed.
The iteration is the same Gauss-Seidel fixed point as plain sweeping, it just
skips cells whose update cannot change; it stops when no cell is unlocked.

Kernels take arrays, keyword-free scalars and output buffers, and import
nothing but numpy and numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_INF = np.inf


@njit(cache=True, inline="always")
def _update_plain(a: float, b: float, s: float, hx: float, hy: float) -> float:
    """Godunov update from the smaller x-neighbour ``a`` and y-neighbour ``b``."""
    if a == _INF and b == _INF:
        return _INF
    ua = a + s * hx
    ub = b + s * hy
    u1 = min(ua, ub)
    if a == _INF or b == _INF:
        return u1
    # two-sided: (u-a)^2/hx^2 + (u-b)^2/hy^2 = s^2
    wx = 1.0 / (hx * hx)
    wy = 1.0 / (hy * hy)
    A = wx + wy
    B = -2.0 * (a * wx + b * wy)
    C = a * a * wx + b * b * wy - s * s
    disc = B * B - 4.0 * A * C
    if disc < 0.0:
        return u1
    u2 = (-B + np.sqrt(disc)) / (2.0 * A)
    if u2 >= max(a, b):
        return min(u2, u1)
    return u1


@njit(cache=True, inline="always")
def _update_link(a: float, b: float, s: float, sa: float, sb: float, hx: float, hy: float) -> float:
    """Godunov update with link-averaged slowness.

    The cost is piecewise constant on cells, so the segment from a neighbour's
    centre to this cell's centre runs half in each: one-sided updates use the
    mean of the two slownesses, the two-sided one the mean over the three cells
    its simplex touches (``s`` counted twice).
    """
    if a == _INF and b == _INF:
        return _INF
    ua = a + 0.5 * (s + sa) * hx
    ub = b + 0.5 * (s + sb) * hy
    u1 = min(ua, ub)
    if a == _INF or b == _INF:
        return u1
    se = 0.25 * (2.0 * s + sa + sb)
    wx = 1.0 / (hx * hx)
    wy = 1.0 / (hy * hy)
    A = wx + wy
    B = -2.0 * (a * wx + b * wy)
    C = a * a * wx + b * b * wy - se * se
    disc = B * B - 4.0 * A * C
    if disc < 0.0:
        return u1
    u2 = (-B + np.sqrt(disc)) / (2.0 * A)
    if u2 >= max(a, b):
        return min(u2, u1)
    return u1


@njit(cache=True)
def _sweep_plain(
    s: np.ndarray,
    hx: float,
    hy: float,
    u: np.ndarray,
    fixed: np.ndarray,
    link: bool,
    max_sweeps: int,
    tol: float,
    stats: np.ndarray,
) -> None:
    """Plain first-order fast sweeping with locking, in place on ``u``.

    ``fixed`` cells keep their initial value. ``stats`` receives
    (sweeps done, converged 0/1, largest decrease in the last sweep, cell updates).
    """
    ny, nx = u.shape
    unlocked = np.zeros((ny, nx), dtype=np.bool_)
    for i in range(ny):
        for j in range(nx):
            if fixed[i, j] and u[i, j] < _INF:
                if i > 0:
                    unlocked[i - 1, j] = True
                if i < ny - 1:
                    unlocked[i + 1, j] = True
                if j > 0:
                    unlocked[i, j - 1] = True
                if j < nx - 1:
                    unlocked[i, j + 1] = True
    sweeps = 0
    converged = 0
    last_change = 0.0
    updates = 0
    idle = 0
    while sweeps < max_sweeps:
        d = sweeps % 4
        di = 1 if d == 0 or d == 1 else -1
        dj = 1 if d == 0 or d == 2 else -1
        i0 = 0 if di == 1 else ny - 1
        j0 = 0 if dj == 1 else nx - 1
        change = 0.0
        any_unlocked = False
        for ii in range(ny):
            i = i0 + di * ii
            for jj in range(nx):
                j = j0 + dj * jj
                if not unlocked[i, j]:
                    continue
                unlocked[i, j] = False
                if fixed[i, j]:
                    continue
                sij = s[i, j]
                if sij == _INF:
                    continue
                a = _INF
                sa = sij
                if j > 0:
                    a = u[i, j - 1]
                    sa = s[i, j - 1]
                if j < nx - 1 and u[i, j + 1] < a:
                    a = u[i, j + 1]
                    sa = s[i, j + 1]
                b = _INF
                sb = sij
                if i > 0:
                    b = u[i - 1, j]
                    sb = s[i - 1, j]
                if i < ny - 1 and u[i + 1, j] < b:
                    b = u[i + 1, j]
                    sb = s[i + 1, j]
                if link:
                    new = _update_link(a, b, sij, sa, sb, hx, hy)
                else:
                    new = _update_plain(a, b, sij, hx, hy)
                updates += 1
                old = u[i, j]
                if new < old - tol * (1.0 + new):
                    u[i, j] = new
                    dec = old - new if old < _INF else _INF
                    if dec > change:
                        change = dec
                    any_unlocked = True
                    if i > 0:
                        unlocked[i - 1, j] = True
                    if i < ny - 1:
                        unlocked[i + 1, j] = True
                    if j > 0:
                        unlocked[i, j - 1] = True
                    if j < nx - 1:
                        unlocked[i, j + 1] = True
        sweeps += 1
        last_change = change
        if not any_unlocked:
            idle += 1
            # every direction saw nothing to do: the fixed point is reached
            if idle >= 1:
                converged = 1
                break
        else:
            idle = 0
    stats[0] = sweeps
    stats[1] = converged
    stats[2] = last_change
    stats[3] = updates


@njit(cache=True)
def _init_source(
    s: np.ndarray,
    hx: float,
    hy: float,
    x0: float,
    y0: float,
    radius: float,
    u: np.ndarray,
    fixed: np.ndarray,
) -> float:
    """Exact initialisation around a point source, in place.

    Cells within ``radius`` metres of the source get ``u = s0 * distance`` and
    are fixed, provided the whole disc has the source's slowness (the local
    solution is then exact); otherwise only the cells whose centre is within
    one cell diagonal are set that way. Returns ``s0``.
    """
    ny, nx = u.shape
    ic = min(max(int(np.floor(y0 / hy + 0.5)), 0), ny - 1)
    jc = min(max(int(np.floor(x0 / hx + 0.5)), 0), nx - 1)
    s0 = s[ic, jc]
    ri = int(np.ceil(radius / hy)) + 1
    rj = int(np.ceil(radius / hx)) + 1
    uniform = True
    for i in range(max(ic - ri, 0), min(ic + ri + 1, ny)):
        for j in range(max(jc - rj, 0), min(jc + rj + 1, nx)):
            dx = j * hx - x0
            dy = i * hy - y0
            if dx * dx + dy * dy <= radius * radius and s[i, j] != s0:
                uniform = False
    rad = radius if uniform else np.sqrt(hx * hx + hy * hy) * 0.999
    for i in range(max(ic - ri, 0), min(ic + ri + 1, ny)):
        for j in range(max(jc - rj, 0), min(jc + rj + 1, nx)):
            dx = j * hx - x0
            dy = i * hy - y0
            d2 = dx * dx + dy * dy
            if (d2 <= rad * rad or (i == ic and j == jc)) and s[i, j] < _INF:
                u[i, j] = s0 * np.sqrt(d2)
                fixed[i, j] = True
    return s0


@njit(cache=True)
def solve_one(
    s: np.ndarray,
    hx: float,
    hy: float,
    x0: float,
    y0: float,
    accurate: bool,
    init_radius: float,
    max_sweeps: int,
    tol: float,
    out: np.ndarray,
    stats: np.ndarray,
) -> None:
    """Solve one point source into ``out`` (u, cost units).

    ``accurate=False``: plain first-order sweeping (the paper's scheme).
    ``accurate=True``: link-averaged slowness, then second-order sweeps on the
    converged first-order field. ``stats`` receives (sweeps, converged,
    last change, cell updates).
    """
    ny, nx = s.shape
    fixed = np.zeros((ny, nx), dtype=np.bool_)
    out[:, :] = _INF
    stats[:] = 0.0
    _init_source(s, hx, hy, x0, y0, init_radius, out, fixed)
    _sweep_plain(s, hx, hy, out, fixed, accurate, max_sweeps, tol, stats)
    if accurate:
        conv1 = stats[1]
        _sweep_second(s, hx, hy, out, fixed, True, max_sweeps, tol, stats)
        stats[1] = min(conv1, stats[1])


@njit(cache=True, parallel=True)
def solve_many(
    s: np.ndarray,
    hx: float,
    hy: float,
    src_xy: np.ndarray,
    accurate: bool,
    init_radius: float,
    max_sweeps: int,
    tol: float,
    out: np.ndarray,
    stats: np.ndarray,
) -> None:
    """Solve ``len(src_xy)`` independent sources in parallel threads.

    ``src_xy``: (n, 2) source positions (x, y) in metres in the kernel frame;
    ``out``: (n, ny, nx); ``stats``: (n, 4).
    """
    n = src_xy.shape[0]
    for k in prange(n):
        solve_one(
            s,
            hx,
            hy,
            src_xy[k, 0],
            src_xy[k, 1],
            accurate,
            init_radius,
            max_sweeps,
            tol,
            out[k],
            stats[k],
        )


@njit(cache=True)
def _sweep_second(
    s: np.ndarray,
    hx: float,
    hy: float,
    u: np.ndarray,
    fixed: np.ndarray,
    link: bool,
    max_sweeps: int,
    tol: float,
    stats: np.ndarray,
) -> None:
    """Second-order sweeps on a converged first-order field, in place.

    One-sided second-order differences (as order-2 fast marching) where the two
    upwind cells are monotone, first order elsewhere; locking as above. Cells
    may go up or down; the iteration stops when no cell moves by more than
    ``tol`` (relative) or after ``max_sweeps``.
    """
    ny, nx = u.shape
    unlocked = np.ones((ny, nx), dtype=np.bool_)
    sweeps = 0
    converged = 0
    last_change = 0.0
    updates = 0
    while sweeps < max_sweeps:
        d = sweeps % 4
        di = 1 if d == 0 or d == 1 else -1
        dj = 1 if d == 0 or d == 2 else -1
        i0 = 0 if di == 1 else ny - 1
        j0 = 0 if dj == 1 else nx - 1
        change = 0.0
        any_unlocked = False
        for ii in range(ny):
            i = i0 + di * ii
            for jj in range(nx):
                j = j0 + dj * jj
                if not unlocked[i, j]:
                    continue
                unlocked[i, j] = False
                if fixed[i, j]:
                    continue
                sij = s[i, j]
                if sij == _INF:
                    continue
                # x axis
                a = _INF
                ahx = hx
                a1 = _INF
                sa = sij
                if j > 0:
                    a1 = u[i, j - 1]
                    a = a1
                    sa = s[i, j - 1]
                    if j > 1 and u[i, j - 2] <= a1 and s[i, j - 1] == sij and s[i, j - 2] == sij:
                        a = (4.0 * a1 - u[i, j - 2]) / 3.0
                        ahx = 2.0 * hx / 3.0
                if j < nx - 1 and u[i, j + 1] < a1:
                    a1 = u[i, j + 1]
                    a = a1
                    ahx = hx
                    sa = s[i, j + 1]
                    if (
                        j < nx - 2
                        and u[i, j + 2] <= a1
                        and s[i, j + 1] == sij
                        and s[i, j + 2] == sij
                    ):
                        a = (4.0 * a1 - u[i, j + 2]) / 3.0
                        ahx = 2.0 * hx / 3.0
                b = _INF
                bhy = hy
                b1 = _INF
                sb = sij
                if i > 0:
                    b1 = u[i - 1, j]
                    b = b1
                    sb = s[i - 1, j]
                    if i > 1 and u[i - 2, j] <= b1 and s[i - 1, j] == sij and s[i - 2, j] == sij:
                        b = (4.0 * b1 - u[i - 2, j]) / 3.0
                        bhy = 2.0 * hy / 3.0
                if i < ny - 1 and u[i + 1, j] < b1:
                    b1 = u[i + 1, j]
                    b = b1
                    bhy = hy
                    sb = s[i + 1, j]
                    if (
                        i < ny - 2
                        and u[i + 2, j] <= b1
                        and s[i + 1, j] == sij
                        and s[i + 2, j] == sij
                    ):
                        b = (4.0 * b1 - u[i + 2, j]) / 3.0
                        bhy = 2.0 * hy / 3.0
                if link:
                    new = _update_link(a, b, sij, sa, sb, ahx, bhy)
                else:
                    new = _update_plain(a, b, sij, ahx, bhy)
                updates += 1
                old = u[i, j]
                if new == _INF:
                    continue
                diff = abs(new - old)
                if diff > tol * (1.0 + new):
                    u[i, j] = new
                    if diff > change:
                        change = diff
                    any_unlocked = True
                    if i > 0:
                        unlocked[i - 1, j] = True
                    if i < ny - 1:
                        unlocked[i + 1, j] = True
                    if j > 0:
                        unlocked[i, j - 1] = True
                    if j < nx - 1:
                        unlocked[i, j + 1] = True
                    if i > 1:
                        unlocked[i - 2, j] = True
                    if i < ny - 2:
                        unlocked[i + 2, j] = True
                    if j > 1:
                        unlocked[i, j - 2] = True
                    if j < nx - 2:
                        unlocked[i, j + 2] = True
        sweeps += 1
        last_change = change
        if not any_unlocked:
            converged = 1
            break
    stats[0] += sweeps
    stats[1] = converged
    stats[2] = last_change
    stats[3] += updates
