"""Joint choice of where each UAV drops its next drifters (receding horizon).

Each of j UAVs drops one drifter per step for h steps; the drop at step s
must lie in the UAV's reachable set from its drop at step s - 1 (or from its
current cell), off no-fly cells, and at least ``min_separation_m`` from the
other UAVs' drops of the same step (never the same cell). Every drop adds
two rows (c_x, c_y) of the linear PCE model; the plan minimises a design
criterion of all rows, past measurements included (their information is
``prior_info``).

Methods:

``exhaustive``
    Every joint plan, for small problems (and tests): exact.
``greedy``
    Step by step and UAV by UAV, the drop that lowers the criterion most;
    then exchange rounds: each drop in turn is re-chosen with all others
    fixed (keeping its step's reachability from the previous drop and to the
    next one) until no single change helps. Not certified; the
    convex-relaxation bound of the issue is future work.

Criteria are those of :mod:`swarm.sensing.design`, evaluated in the
information form: F = prior_info + sum over drops of R^T R / sigma_e^2 (R the
drop's 2 x k rows), and for the paper's criterion G = sum R^T R with
g = sum R^T (2 delta, 2 delta).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InfeasibleError, InputError
from swarm.sensing.reachable import reachable_cells

__all__ = ["DropPlan", "RowsFn", "plan_drops", "plan_two_step_exact"]

#: rows(step, cells (n, 2)) -> (n, 2, k) PCE rows (c_x, c_y) in normalised parameters.
RowsFn = Callable[[int, NDArray[np.int64]], NDArray[np.float64]]


@dataclass(frozen=True)
class DropPlan:
    """The chosen drops.

    Attributes
    ----------
    cells : ndarray (j, h, 2)
        (row, col) of UAV u's drop at planning step s.
    value : float
        The criterion of the plan (with the past information).
    method : str
    evaluations : int
        Criterion evaluations (work measure).
    """

    cells: NDArray[np.int64]
    value: float
    method: str
    evaluations: int


class _Scorer:
    """Criterion values of the accumulated information plus candidate drops."""

    def __init__(
        self, criterion: str, k: int, prior_info: NDArray[np.float64], sigma_e: float, delta: float
    ):
        if criterion not in ("a_opt", "d_opt", "e_opt", "paper"):
            raise InputError(f"criterion {criterion!r} is not supported by the planner")
        self.criterion = criterion
        self.k = k
        self.f0 = prior_info
        self.w = 1.0 / (sigma_e * sigma_e)
        self.two_delta = 2.0 * delta
        self.evaluations = 0
        # past measurements' rows for the paper's criterion (it has no prior term)
        self.g_past = np.zeros((k, k))
        self.gv_past = np.zeros(k)

    def stats(self, rows: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per candidate (n, 2, k): its R^T R and R^T (2 delta 1)."""
        rtr = np.einsum("nri,nrj->nij", rows, rows)
        rtg = self.two_delta * rows.sum(axis=1)
        return rtr, rtg

    def value(self, g: NDArray[np.float64], gv: NDArray[np.float64]) -> NDArray[np.float64]:
        """Criterion for stacked (n, k, k) sums of R^T R and (n, k) of R^T 2delta."""
        self.evaluations += g.shape[0]
        if self.criterion == "paper":
            g = g + self.g_past[None]
            gv = gv + self.gv_past[None]
            out = np.full(g.shape[0], np.inf)
            ok = np.linalg.cond(g) < 1e12
            if ok.any():
                sol = np.linalg.solve(g[ok], gv[ok][..., None])[..., 0]
                out[ok] = np.linalg.norm(sol, axis=1)
            return out
        f = self.f0[None] + self.w * g
        if self.criterion == "a_opt":
            return np.trace(np.linalg.inv(f), axis1=1, axis2=2)
        if self.criterion == "d_opt":
            sign, logdet = np.linalg.slogdet(f)
            return np.where(sign > 0, -logdet, np.inf)
        lam = np.linalg.eigvalsh(f)[:, 0]
        return np.where(lam > 0, 1.0 / np.maximum(lam, 1e-300), np.inf)


def _separated(
    cell: NDArray[np.int64], others: list[NDArray[np.int64]], sep_cells: tuple[float, float, float]
) -> bool:
    hx, hy, sep = sep_cells
    for o in others:
        d2 = ((cell[0] - o[0]) * hy) ** 2 + ((cell[1] - o[1]) * hx) ** 2
        if (cell[0] == o[0] and cell[1] == o[1]) or d2 < sep * sep:
            return False
    return True


def plan_drops(
    rows: RowsFn,
    starts: NDArray[np.int64],
    *,
    horizon: int,
    first_step: int,
    radius_m: float,
    spacing: tuple[float, float],
    shape: tuple[int, int],
    k: int,
    prior_info: NDArray[np.float64] | None = None,
    sigma_e: float = 0.05,
    delta: float | None = None,
    criterion: str = "a_opt",
    min_separation_m: float = 0.0,
    no_fly: NDArray[np.bool_] | None = None,
    method: str = "greedy",
    exchange_rounds: int = 5,
    past_rows: NDArray[np.float64] | None = None,
) -> DropPlan:
    """Plan ``horizon`` drops for every UAV (see the module docstring).

    Parameters
    ----------
    rows : callable
        ``rows(step, cells) -> (n, 2, k)``; ``step`` is the database step index
        (``first_step + s``).
    starts : (j, 2)
        The UAVs' current cells.
    prior_info : (k, k), optional
        Information of the prior and of every past measurement; the identity
        (the normalised prior alone) by default.
    sigma_e, delta : float
        Measurement error standard deviation and bound (m/s); delta defaults
        to sqrt(3) sigma_e.
    past_rows : (m, k), optional
        Rows of the past measurements, for the paper's criterion, which
        stacks past and planned rows (the other criteria take the past
        through ``prior_info``).
    """
    st = np.atleast_2d(np.asarray(starts, dtype=np.int64))
    j = st.shape[0]
    if horizon < 1 or j < 1:
        raise InputError(f"need at least one UAV and one step, got {j} UAVs, horizon {horizon}")
    if not sigma_e > 0:
        raise InputError(f"sigma_e must be > 0, got {sigma_e}")
    f0 = np.eye(k) if prior_info is None else np.asarray(prior_info, dtype=np.float64)
    scorer = _Scorer(criterion, k, f0, sigma_e, np.sqrt(3.0) * sigma_e if delta is None else delta)
    if past_rows is not None:
        pr = np.asarray(past_rows, dtype=np.float64).reshape(-1, k)
        scorer.g_past = pr.T @ pr
        scorer.gv_past = pr.T @ np.full(len(pr), scorer.two_delta)
    sep = (float(spacing[0]), float(spacing[1]), float(min_separation_m))
    hx, hy = float(spacing[0]), float(spacing[1])

    def reach(cell: NDArray[np.int64]) -> NDArray[np.int64]:
        return reachable_cells(
            (int(cell[0]), int(cell[1])), radius_m, spacing, shape, no_fly=no_fly
        )

    def within(a: NDArray[np.int64], b: NDArray[np.int64]) -> bool:
        return ((a[0] - b[0]) * hy) ** 2 + ((a[1] - b[1]) * hx) ** 2 <= radius_m * radius_m * (
            1 + 1e-12
        )

    plan = np.zeros((j, horizon, 2), dtype=np.int64)
    g = np.zeros((k, k))
    gv = np.zeros(k)
    row_cache: dict[tuple[int, int, int], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}

    def cand_stats(
        step: int, cells: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        r = np.asarray(rows(first_step + step, cells), dtype=np.float64)
        if r.shape != (len(cells), 2, k) or not np.isfinite(r).all():
            raise InputError(f"rows() must return finite (n, 2, {k}) arrays, got {r.shape}")
        rtr, rtg = scorer.stats(r)
        for c, a, b in zip(cells, rtr, rtg, strict=True):
            row_cache[(step, int(c[0]), int(c[1]))] = (a, b)
        return rtr, rtg

    if method == "exhaustive":
        return _exhaustive(st, horizon, reach, cand_stats, scorer, sep)
    if method != "greedy":
        raise InputError(f"method must be 'greedy' or 'exhaustive', got {method!r}")
    # greedy construction
    for s in range(horizon):
        for u in range(j):
            prev = st[u] if s == 0 else plan[u, s - 1]
            cells = reach(prev)
            others = [plan[v, s] for v in range(u)]
            keep = np.array([_separated(c, others, sep) for c in cells], dtype=bool)
            cells = cells[keep]
            if len(cells) == 0:
                raise InfeasibleError(f"UAV {u} has no allowed drop at step {s} (separation)")
            rtr, rtg = cand_stats(s, cells)
            vals = scorer.value(g[None] + rtr, gv[None] + rtg)
            best = int(np.argmin(vals))
            plan[u, s] = cells[best]
            g = g + rtr[best]
            gv = gv + rtg[best]
    value = float(scorer.value(g[None], gv[None])[0])
    # exchange rounds
    for _ in range(exchange_rounds):
        improved = False
        for s in range(horizon):
            for u in range(j):
                a, b = row_cache[(s, int(plan[u, s, 0]), int(plan[u, s, 1]))]
                g_rest, gv_rest = g - a, gv - b
                prev = st[u] if s == 0 else plan[u, s - 1]
                cells = reach(prev)
                ok = np.ones(len(cells), dtype=bool)
                if s + 1 < horizon:
                    ok &= np.array([within(c, plan[u, s + 1]) for c in cells], dtype=bool)
                others = [plan[v, s] for v in range(j) if v != u]
                ok &= np.array([_separated(c, others, sep) for c in cells], dtype=bool)
                cells = cells[ok]
                rtr, rtg = cand_stats(s, cells)
                vals = scorer.value(g_rest[None] + rtr, gv_rest[None] + rtg)
                best = int(np.argmin(vals))
                if vals[best] < value * (1.0 - 1e-12):
                    plan[u, s] = cells[best]
                    g = g_rest + rtr[best]
                    gv = gv_rest + rtg[best]
                    value = float(vals[best])
                    improved = True
        if not improved:
            break
    return DropPlan(cells=plan, value=value, method="greedy", evaluations=scorer.evaluations)


def _exhaustive(
    st: NDArray[np.int64],
    horizon: int,
    reach: Callable[[NDArray[np.int64]], NDArray[np.int64]],
    cand_stats: Callable[[int, NDArray[np.int64]], tuple[NDArray[np.float64], NDArray[np.float64]]],
    scorer: _Scorer,
    sep: tuple[float, float, float],
) -> DropPlan:
    """Every joint plan (small problems only)."""
    j = st.shape[0]
    k = scorer.k
    # every single-UAV path of `horizon` drops
    paths: list[list[tuple[tuple[int, int], ...]]] = []
    for u in range(j):
        seqs: list[tuple[tuple[int, int], ...]] = [()]
        for s in range(horizon):
            nxt = []
            for seq in seqs:
                prev = st[u] if s == 0 else np.array(seq[-1])
                for c in reach(prev):
                    nxt.append((*seq, (int(c[0]), int(c[1]))))
            seqs = nxt
        paths.append(seqs)
    stats: dict[tuple[int, int, int], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for s in range(horizon):
        cells = np.array(sorted({p[s] for ps in paths for p in ps}), dtype=np.int64)
        rtr, rtg = cand_stats(s, cells)
        for c, a, b in zip(cells, rtr, rtg, strict=True):
            stats[(s, int(c[0]), int(c[1]))] = (a, b)
    best_val = np.inf
    best: tuple[tuple[tuple[int, int], ...], ...] | None = None
    n_total = int(np.prod([len(p) for p in paths], dtype=np.float64))
    if n_total > 2_000_000:
        raise InputError(
            f"exhaustive search over {n_total} joint plans is too large; use method='greedy'"
        )
    for combo in itertools.product(*paths):
        ok = True
        for s in range(horizon):
            cs = [np.array(p[s]) for p in combo]
            for a in range(j):
                if not _separated(cs[a], cs[:a], sep):
                    ok = False
                    break
            if not ok:
                break
        if not ok:
            continue
        g = np.zeros((k, k))
        gv = np.zeros(k)
        for p in combo:
            for s in range(horizon):
                a2, b2 = stats[(s, *p[s])]
                g = g + a2
                gv = gv + b2
        v = float(scorer.value(g[None], gv[None])[0])
        if v < best_val:
            best_val = v
            best = combo
    if best is None:
        raise InfeasibleError("no joint plan satisfies the separation")
    cells_out = np.array([[list(c) for c in p] for p in best], dtype=np.int64)
    return DropPlan(
        cells=cells_out, value=best_val, method="exhaustive", evaluations=scorer.evaluations
    )


def plan_two_step_exact(
    rows: RowsFn,
    starts: NDArray[np.int64],
    *,
    first_step: int,
    radius_m: float,
    spacing: tuple[float, float],
    shape: tuple[int, int],
    k: int,
    prior_info: NDArray[np.float64] | None = None,
    sigma_e: float = 0.05,
    min_separation_m: float = 0.0,
    no_fly: NDArray[np.bool_] | None = None,
) -> DropPlan:
    """Proven A-optimal plan for 2 UAVs x 2 steps, by branch and bound.

    The incumbent is the greedy plan. A node fixes some drops with information
    F; each UAV's remaining drop comes from a known candidate set whose
    information is at most beta_u I (beta_u the largest eigenvalue of R^T R /
    sigma_e^2 over the set), so trace((F + sum beta_u I)^-1) is a lower bound
    of every completion; nodes whose bound reaches the incumbent are pruned.
    Step-1 pairs are explored best bound first; the last drop of each branch
    is evaluated for all candidates at once.

    Exact, but the eigenvalue bound is loose. With the paper's reachable sets
    (about 235 cells per drop on the 50x50 canyon, with the first-order canyon
    database) it did not finish within 10 minutes. It is fine for small
    sets; a tighter bound is needed to meet the 0.5 s target.
    """
    st = np.atleast_2d(np.asarray(starts, dtype=np.int64))
    if st.shape[0] != 2:
        raise InputError(f"the exact planner is for 2 UAVs, got {st.shape[0]}")
    common = dict(
        first_step=first_step, radius_m=radius_m, spacing=spacing, shape=shape, k=k,
        prior_info=prior_info, sigma_e=sigma_e, min_separation_m=min_separation_m, no_fly=no_fly,
    )  # fmt: skip
    inc = plan_drops(rows, st, horizon=2, method="greedy", **common)  # type: ignore[arg-type]
    best_val, best_cells = inc.value, inc.cells.copy()
    f0 = np.eye(k) if prior_info is None else np.asarray(prior_info, dtype=np.float64)
    w = 1.0 / (sigma_e * sigma_e)
    hx, hy = float(spacing[0]), float(spacing[1])
    sep2 = float(min_separation_m) ** 2
    evals = inc.evaluations

    def reach(c: NDArray[np.int64]) -> NDArray[np.int64]:
        return reachable_cells((int(c[0]), int(c[1])), radius_m, spacing, shape, no_fly=no_fly)

    def info(step: int, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        r = np.asarray(rows(first_step + step, cells), dtype=np.float64)
        return w * np.einsum("nri,nrj->nij", r, r)

    def apart(a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Rows of a (n, 2) far enough from the cell b."""
        d2 = ((a[:, 0] - b[0]) * hy) ** 2 + ((a[:, 1] - b[1]) * hx) ** 2
        return (d2 >= sep2) & ~((a[:, 0] == b[0]) & (a[:, 1] == b[1]))

    def lower(f: NDArray[np.float64], beta: NDArray[np.float64] | float) -> NDArray[np.float64]:
        lam = np.linalg.eigvalsh(f)
        return (1.0 / (lam + np.asarray(beta)[..., None])).sum(axis=-1)

    c1 = [reach(st[0]), reach(st[1])]
    i1 = [info(0, c1[0]), info(0, c1[1])]
    # second-step candidate sets and their information bound, per first drop
    nxt: list[list[NDArray[np.int64]]] = [[reach(c) for c in c1[u]] for u in range(2)]
    nxt_info: list[list[NDArray[np.float64]]] = [[info(1, c) for c in nxt[u]] for u in range(2)]
    beta = [
        np.array([np.linalg.eigvalsh(m).max(axis=-1).max() for m in nxt_info[u]]) for u in range(2)
    ]
    # all step-1 pairs with their bound, best first
    fa = f0[None, None] + i1[0][:, None] + i1[1][None, :]  # (n0, n1, k, k)
    lb = lower(fa, beta[0][:, None] + beta[1][None, :])
    evals += lb.size
    order = np.argsort(lb, axis=None)
    for flat in order:
        a, b = np.unravel_index(flat, lb.shape)
        if lb[a, b] >= best_val:
            break  # every later pair has a larger bound
        ca, cb = c1[0][a], c1[1][b]
        if not apart(ca[None], cb)[0]:
            continue
        f_ab = fa[a, b]
        # UAV 0's second drop: bound each with UAV 1's beta, then finish UAV 1 exactly
        cands0, inf0 = nxt[0][a], nxt_info[0][a]
        f_abc = f_ab[None] + inf0
        lb_c = lower(f_abc, float(beta[1][b]))
        evals += len(lb_c)
        for ci in np.argsort(lb_c):
            if lb_c[ci] >= best_val:
                break
            cands1, inf1 = nxt[1][b], nxt_info[1][b]
            ok = apart(cands1, cands0[ci])
            if not ok.any():
                continue
            vals = np.trace(np.linalg.inv(f_abc[ci][None] + inf1[ok]), axis1=1, axis2=2)
            evals += len(vals)
            d = int(np.argmin(vals))
            if vals[d] < best_val:
                best_val = float(vals[d])
                best_cells = np.array([[ca, cands0[ci]], [cb, cands1[ok][d]]], dtype=np.int64)
    return DropPlan(cells=best_cells, value=best_val, method="exact", evaluations=evals)
