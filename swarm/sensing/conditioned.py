"""Planning rows that know the past: a new drop's information given correlated model error.

The flood model's error is correlated in space and time (correlation length
and time of :class:`~swarm.sensing.posterior.ModelError`: on the canyon about
200 m and 1000 s, eleven planning steps). A drop next to an earlier one, or at
the same place a few steps later, shares most of its model error: it adds
little the estimator does not know. Rows whitened as if every error were
independent ignore this, and a planner that trusts them keeps dropping where
the sensitivities are largest; in the world with model error such plans were
no better than random drops (docs/sensing.md).

:class:`ConditionedSurrogate` wraps a planner's surrogate so that its rows are
the new observation's *innovation* given the past ones (sequential
generalised least squares, exact for one new observation): with ``e_p`` the
past observations' errors (covariance ``R``, rows ``H``) and ``k`` the model
error's covariance between a candidate and them,

    row = J - k^T R^-1 H,    sigma_model^2 = s_model^2 - k^T R^-1 k,

so that, with the posterior information (which holds the past observations
by GLS), adding the row is the exact A-optimal value of the drop. Between the
drops of one plan the correlation is left out (their separation keeps it
small).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.sensing.model import FieldSurrogate
from swarm.sensing.posterior import ModelError, Posterior, Reads, error_covariance

__all__ = ["ConditionedSurrogate"]


class ConditionedSurrogate:
    """``base``'s rows as innovations given the past reads (module docstring).

    Parameters
    ----------
    base : FieldSurrogate
        The planner's surrogate (the local one of the posterior).
    posterior : Posterior
        The current posterior (its local fit gives the past rows).
    reads : Reads
        Every read so far (the posterior's).
    model_error : ModelError
    times_s : (T,) array
        Flood time of each database step, s (a candidate's time).
    spacing : (hx, hy)
        Cell size, m (a candidate sits at its cell's centre).
    """

    def __init__(
        self,
        base: FieldSurrogate,
        posterior: Posterior,
        reads: Reads,
        model_error: ModelError,
        times_s: ArrayLike,
        spacing: tuple[float, float],
    ) -> None:
        self.base = base
        self.k = base.k
        self.shape = base.shape
        self.has_depth = bool(getattr(base, "has_depth", False))
        self.first = int(getattr(base, "first", 0))
        self.me = model_error
        self.times = np.asarray(times_s, dtype=np.float64)
        self.spacing = spacing
        self.m = reads.m
        if reads.m == 0:
            return
        idx, kind, y, sd, _ = reads.stacked()
        _, h, fsd = posterior.fit.predict(posterior.mean, reads, kind, idx)
        r = error_covariance(reads, idx, kind, y, sd, fsd, model_error)
        chol = np.linalg.cholesky(r)
        self._chol = chol
        self._wh = np.linalg.solve(chol, h)  # L^-1 H
        self._kind = kind
        self._xy = reads.xy_m[idx]
        self._t = reads.time_s[idx]
        self._msd = model_error.sd(kind, y, reads.steps[idx], reads.pos[idx])

    def _condition(
        self, step: int, cells: ArrayLike, q: int, jac: NDArray[np.float64],
        sm: NDArray[np.float64], value: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
        """(row, model SD) of kind-``q`` observations at ``cells`` given the past."""
        if self.m == 0:
            return jac, sm
        c = np.atleast_2d(np.asarray(cells, dtype=np.int64))
        hx, hy = self.spacing
        xy = np.column_stack([(c[:, 1] + 0.5) * hx, (c[:, 0] + 0.5) * hy])
        t = self.times[int(step)]
        same = self._kind == q
        d2 = ((xy[:, None, :] - self._xy[None, same, :]) ** 2).sum(-1)
        rho = self.me.correlation(d2, np.abs(t - self._t[same])[None])
        cand_sd = self.me.sd(np.full(len(c), q), value, np.full(len(c), int(step)), c)
        kmat = np.zeros((len(c), len(self._kind)))
        kmat[:, same] = rho * cand_sd[:, None] * self._msd[same][None]
        wk = np.linalg.solve(self._chol, kmat.T)  # L^-1 k, (m, n)
        row = jac - wk.T @ self._wh
        var = sm * sm - (wk * wk).sum(axis=0)  # sm holds the model error (and the fit's)
        return row, np.sqrt(np.clip(var, 1e-12, None))

    def at(self, xi: ArrayLike, step: int, cells: ArrayLike) -> tuple[
        NDArray[np.float64], NDArray[np.float64]
    ]:  # fmt: skip
        """(v (n, 2), innovation rows (n, 2, k))."""
        v, jac = self.base.at(xi, step, cells)
        sm = self.base.model_sigma(step, cells)
        out = np.empty_like(jac)
        for q in range(2):
            out[:, q], _ = self._condition(step, cells, q, jac[:, q], sm, v[:, q])
        return v, out

    def depth_at(self, xi: ArrayLike, step: int, cells: ArrayLike) -> tuple[
        NDArray[np.float64], NDArray[np.float64]
    ]:  # fmt: skip
        """(h (n,), innovation rows (n, k))."""
        h, jac = self.base.depth_at(xi, step, cells)
        sm = self.base.depth_model_sigma(step, cells)
        row, _ = self._condition(step, cells, 2, jac, sm, h)
        return h, row

    def model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) conditional error SD of a velocity component (the mean of vx's and vy's)."""
        v, jac = self.base.at(np.asarray(self._xi0()), step, cells)
        sm = self.base.model_sigma(step, cells)
        out = [self._condition(step, cells, q, jac[:, q], sm, v[:, q])[1] for q in range(2)]
        return np.sqrt(0.5 * (out[0] ** 2 + out[1] ** 2))

    def depth_model_sigma(self, step: int, cells: ArrayLike) -> NDArray[np.float64]:
        """(n,) conditional error SD of the depth."""
        h, jac = self.base.depth_at(np.asarray(self._xi0()), step, cells)
        sm = self.base.depth_model_sigma(step, cells)
        return self._condition(step, cells, 2, jac, sm, h)[1]

    def _xi0(self) -> NDArray[np.float64]:
        return np.asarray(getattr(self.base, "xi0", np.zeros(self.k)), dtype=np.float64)
