"""Hermite polynomial chaos expansions fitted by least squares (paper, sec. IV.C).

A model output ``v(x, t)`` that depends on ``k`` Gaussian parameters
``alpha = mean + std * xi`` is written as (eq. 2)

    v(x, t, xi) ~= sum_{j=0}^{P} a_j(x, t) Psi_j(xi),
    Psi_j(xi) = prod_{l=1}^{k} He_{m_jl}(xi_l),

where ``He_n`` are the probabilists' Hermite polynomials (orthogonal under
``N(0, 1)``: ``E[He_m He_n] = n! delta_mn``) and the rows ``m_j`` of
:func:`multi_indices` are all multi-indices of total degree ``<= p``, so
``P + 1 = C(k + p, p)``. The coefficients ``a_j`` of every output cell and time
step are fitted together from an ensemble by one least-squares solve of the
design system (eq. 4), which needs at least ``P + 1`` members.

Moments follow from orthogonality: ``E[v] = a_0`` and
``Var[v] = sum_{j>=1} a_j**2 * prod_l m_jl!``. :meth:`PCE.linear_coefficients`
gives the first-order form ``v = v0 + c^T alpha`` of eq. 5 in physical
parameter units, which the trajectory planner solves against (eq. 6).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_triangular

from swarm.errors import InputError
from swarm.pce.sampling import Prior

__all__ = [
    "PCE",
    "HoldoutError",
    "basis_norms",
    "design_matrix",
    "fit_pce",
    "hermite_he",
    "holdout_error",
    "multi_indices",
    "n_terms",
]

#: Columns of the output matrix solved per block in :func:`fit_pce`, in
#: elements of ``n * columns`` (bounds the float64 working copy to ~128 MB).
_BLOCK_ELEMENTS = 1 << 24


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise InputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def n_terms(k: int, order: int) -> int:
    """Number of basis polynomials ``P + 1 = C(k + p, p)`` of total degree ``<= p``.

    Parameters
    ----------
    k : int
        Number of random parameters, >= 1.
    order : int
        Total polynomial order ``p``, >= 0.

    Returns
    -------
    int
    """
    k = _check_int("k", k, 1)
    order = _check_int("order", order, 0)
    return math.comb(k + order, order)


def _compositions(total: int, k: int) -> Iterator[tuple[int, ...]]:
    """All k-tuples of non-negative integers summing to ``total``, descending lexicographic."""
    if k == 1:
        yield (total,)
        return
    for first in range(total, -1, -1):
        for rest in _compositions(total - first, k - 1):
            yield (first, *rest)


def multi_indices(k: int, p: int) -> npt.NDArray[np.int64]:
    """Total-degree multi-indices of ``k`` variables up to order ``p``.

    Rows are ordered by total degree, then in *descending* lexicographic order
    within a degree, so row 0 is the constant and rows ``1..k`` are the
    first-degree terms ``e_1, ..., e_k`` in parameter order. For ``k = 2, p = 2``:
    ``(0,0), (1,0), (0,1), (2,0), (1,1), (0,2)``.

    Parameters
    ----------
    k : int
        Number of random parameters, >= 1.
    p : int
        Total polynomial order, >= 0.

    Returns
    -------
    ndarray of int64, shape (P+1, k)
        ``P + 1 = C(k + p, p)``; entry ``[j, l]`` is the degree of ``He`` in
        variable ``l`` of basis polynomial ``j``.
    """
    k = _check_int("k", k, 1)
    p = _check_int("p", p, 0)
    rows = [c for d in range(p + 1) for c in _compositions(d, k)]
    return np.array(rows, dtype=np.int64).reshape(len(rows), k)


def hermite_he(x: npt.ArrayLike, max_degree: int) -> npt.NDArray[np.float64]:
    """Probabilists' Hermite polynomials ``He_0 .. He_max_degree`` at ``x``.

    Evaluated by the three-term recurrence ``He_0 = 1``, ``He_1 = x``,
    ``He_{n+1} = x He_n - n He_{n-1}``. They are orthogonal under the standard
    normal density: ``E[He_m(xi) He_n(xi)] = n! delta_mn``.

    Parameters
    ----------
    x : array_like, any shape
        Points (dimensionless, standard-normal coordinates).
    max_degree : int
        Highest degree, >= 0.

    Returns
    -------
    ndarray of float64, shape (*x.shape, max_degree + 1)
        ``out[..., n] = He_n(x)``.
    """
    max_degree = _check_int("max_degree", max_degree, 0)
    xa = np.asarray(x, dtype=np.float64)
    out = np.empty((*xa.shape, max_degree + 1), dtype=np.float64)
    out[..., 0] = 1.0
    if max_degree >= 1:
        out[..., 1] = xa
    for n in range(1, max_degree):
        out[..., n + 1] = xa * out[..., n] - n * out[..., n - 1]
    return out


def basis_norms(indices: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Squared norms ``E[Psi_j^2] = prod_l m_jl!`` of the basis polynomials.

    Parameters
    ----------
    indices : array_like of int, shape (P+1, k)
        Multi-indices, e.g. from :func:`multi_indices`.

    Returns
    -------
    ndarray of float64, shape (P+1,)
    """
    idx = np.asarray(indices, dtype=np.int64)
    if idx.ndim != 2 or np.any(idx < 0):
        raise InputError(
            f"indices: expected non-negative integers of shape (P+1, k), got {idx.shape}"
        )
    fact = np.array([math.factorial(int(d)) for d in range(int(idx.max(initial=0)) + 1)], float)
    return np.prod(fact[idx], axis=1)


def _as_xi(xi: npt.ArrayLike, k: int | None = None, name: str = "xi") -> npt.NDArray[np.float64]:
    arr = np.asarray(xi, dtype=np.float64)
    if arr.ndim != 2 or (k is not None and arr.shape[1] != k) or arr.shape[1] < 1:
        want = f"(n, {k})" if k is not None else "(n, k) with k >= 1"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains non-finite values")
    return arr


def _design(xi: npt.NDArray[np.float64], indices: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """Design matrix ``Psi_j(xi_i)``, shape (n, P+1), for validated inputs."""
    k = indices.shape[1]
    h = hermite_he(xi, int(indices.max(initial=0)))  # (n, k, p+1)
    # h[i, l, indices[j, l]] -> (n, P+1, k), then the product over the variables.
    return np.prod(h[:, np.arange(k)[None, :], indices], axis=2)


def design_matrix(xi: npt.ArrayLike, order: int) -> npt.NDArray[np.float64]:
    """Design matrix of eq. 4: ``A[i, j] = Psi_j(xi_i)``.

    Parameters
    ----------
    xi : array_like, shape (n, k)
        Standard-normal coordinates of the ensemble members.
    order : int
        Total polynomial order ``p``, >= 0.

    Returns
    -------
    ndarray of float64, shape (n, P+1)
        Columns in the order of :func:`multi_indices` ``(k, order)``.
    """
    arr = _as_xi(xi)
    return _design(arr, multi_indices(arr.shape[1], order))


@dataclass(frozen=True, eq=False)
class PCE:
    """A fitted Hermite polynomial chaos expansion of an array-valued output.

    Parameters
    ----------
    order : int
        Total polynomial order ``p``.
    indices : ndarray of int64, shape (P+1, k)
        Multi-indices, equal to :func:`multi_indices` ``(k, order)``.
    coef : ndarray of float64, shape (P+1, ...)
        Coefficient ``a_j`` of every output element, in the output's units
        (e.g. m s^-1 for a velocity, m for a depth); trailing shape = the
        output's shape per member, e.g. (T, ny, nx).
    priors : tuple of Prior, length k, or None
        Priors mapping ``xi`` to physical parameters ``alpha = mean + std * xi``;
        needed by :meth:`linear_coefficients` unless passed there.
    """

    order: int
    indices: npt.NDArray[np.int64]
    coef: npt.NDArray[np.float64]
    priors: tuple[Prior, ...] | None = None

    def __post_init__(self) -> None:
        order = _check_int("order", self.order, 0)
        idx = np.asarray(self.indices, dtype=np.int64)
        if idx.ndim != 2 or idx.shape[1] < 1:
            raise InputError(f"indices: expected shape (P+1, k), got {idx.shape}")
        if not np.array_equal(idx, multi_indices(idx.shape[1], order)):
            raise InputError(
                f"indices: not the total-degree multi-indices of k={idx.shape[1]}, order={order}"
            )
        coef = np.asarray(self.coef, dtype=np.float64)
        if coef.ndim < 1 or coef.shape[0] != idx.shape[0]:
            raise InputError(f"coef: expected shape ({idx.shape[0]}, ...), got {coef.shape}")
        priors = None if self.priors is None else tuple(self.priors)
        if priors is not None and len(priors) != idx.shape[1]:
            raise InputError(f"priors: expected {idx.shape[1]} priors, got {len(priors)}")
        object.__setattr__(self, "order", order)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "priors", priors)

    @property
    def n_params(self) -> int:
        """Number of random parameters ``k``."""
        return int(self.indices.shape[1])

    @property
    def n_terms(self) -> int:
        """Number of basis polynomials ``P + 1``."""
        return int(self.indices.shape[0])

    @property
    def output_shape(self) -> tuple[int, ...]:
        """Shape of the output of one member, ``coef.shape[1:]``."""
        return tuple(self.coef.shape[1:])

    @property
    def mean(self) -> npt.NDArray[np.float64]:
        """Mean of the output under the priors, ``a_0``; shape ``output_shape``."""
        return self.coef[0]

    @property
    def variance(self) -> npt.NDArray[np.float64]:
        """Variance under the priors, ``sum_{j>=1} a_j**2 prod_l m_jl!``; shape ``output_shape``.

        In the output's units squared.
        """
        norms = basis_norms(self.indices)[1:]
        c = self.coef[1:].reshape(self.n_terms - 1, -1)
        return np.asarray(norms @ (c * c), dtype=np.float64).reshape(self.output_shape)

    def evaluate(self, xi: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Evaluate the expansion at standard-normal points.

        Parameters
        ----------
        xi : array_like, shape (n, k) or (k,)
            Standard-normal coordinates (use :func:`~swarm.pce.sampling.to_xi`
            for physical parameters).

        Returns
        -------
        ndarray of float64, shape (n, ...) or ``output_shape`` for a single point
        """
        arr = np.asarray(xi, dtype=np.float64)
        single = arr.ndim == 1
        arr = _as_xi(arr[None, :] if single else arr, self.n_params)
        a = _design(arr, self.indices)
        out = (a @ self.coef.reshape(self.n_terms, -1)).reshape(arr.shape[0], *self.output_shape)
        return out[0] if single else out

    def linear_coefficients(
        self, priors: Sequence[Prior] | None = None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """First-order form ``v = v0 + c^T alpha`` of eq. 5, in physical parameter units.

        With ``alpha_l = mean_l + std_l xi_l``: for ``order == 1`` this is exact,
        ``c_l = a_l / std_l`` and ``v0 = a_0 - sum_l a_l mean_l / std_l``, where
        ``a_l`` is the coefficient of ``He_1(xi_l)``. For ``order > 1`` it is the
        linearisation at the prior mean: ``c_l = (dv/dxi_l)(0) / std_l`` and
        ``v0 = v(xi=0) - c^T mean`` (the tangent plane of the expansion at
        ``alpha = mean``). For ``order == 0``, ``c = 0`` and ``v0 = a_0``.

        Parameters
        ----------
        priors : sequence of Prior, length k, optional
            Priors defining the physical units; defaults to :attr:`priors`.

        Returns
        -------
        v0 : ndarray of float64, shape ``output_shape``
            Intercept, in the output's units.
        c : ndarray of float64, shape (k, *output_shape)
            ``c[l]`` is the sensitivity to parameter ``l``, in output units per
            unit of ``priors[l].unit``. Parameter axis first, like :attr:`coef`;
            ``np.moveaxis(c, 0, -1)`` gives the per-cell vectors of eq. 6.

        Raises
        ------
        swarm.errors.InputError
            No priors here or on the expansion, or the wrong number of them.
        """
        use = priors if priors is not None else self.priors
        if use is None:
            raise InputError(
                "linear_coefficients: no priors; pass transform= to fit_pce or priors= here"
            )
        if len(use) != self.n_params:
            raise InputError(f"priors: expected {self.n_params} priors, got {len(use)}")
        mean = np.array([p.mean for p in use], dtype=np.float64)
        std = np.array([p.std for p in use], dtype=np.float64)
        k, idx = self.n_params, self.indices
        he0 = hermite_he(0.0, self.order)  # He_n(0), shape (order+1,)
        psi0 = np.prod(he0[idx], axis=1)  # Psi_j(0), shape (P+1,)
        # dPsi_j/dxi_l (0) = m_jl He_{m_jl - 1}(0) prod_{q != l} He_{m_jq}(0), using He_n' = n He_{n-1}.
        grad = np.zeros((k, self.n_terms), dtype=np.float64)
        for par in range(k):
            m = idx[:, par]
            others = np.prod(np.delete(he0[idx], par, axis=1), axis=1)
            grad[par] = np.where(m > 0, m * he0[np.maximum(m - 1, 0)], 0.0) * others
        flat = self.coef.reshape(self.n_terms, -1)
        c = (grad @ flat) / std[:, None]
        v0 = psi0 @ flat - mean @ c
        return v0.reshape(self.output_shape), c.reshape(k, *self.output_shape)


def fit_pce(
    xi: npt.ArrayLike,
    outputs: npt.ArrayLike,
    order: int,
    *,
    transform: Sequence[Prior] | None = None,
) -> PCE:
    """Fit a Hermite PCE to ensemble outputs by least squares (eq. 4).

    One QR factorisation of the design matrix ``A`` (n, P+1) solves
    ``min ||A a - y||`` for every output element at once, with the outputs
    reshaped to ``(n, m)``; ``a = R^-1 Q^T Y`` is computed in column blocks so
    the float64 working copy stays bounded whatever the trailing shape.

    Parameters
    ----------
    xi : array_like, shape (n, k)
        Standard-normal coordinates of the members (the ``xi`` returned by
        :func:`~swarm.pce.sampling.sample_priors`).
    outputs : array_like, shape (n, ...)
        Output of each member, any trailing shape, e.g. (n, T, ny, nx) for a
        velocity field in m s^-1; finite values.
    order : int
        Total polynomial order ``p`` >= 0 (the paper uses 1).
    transform : sequence of Prior, length k, optional
        The priors that map ``xi`` to physical parameters,
        ``alpha = mean + std * xi``; stored on the result for
        :meth:`PCE.linear_coefficients`.

    Returns
    -------
    PCE
        ``coef`` of shape (P+1, ...), float64.

    Raises
    ------
    swarm.errors.InputError
        Fewer members than basis polynomials (``n < P + 1``), mismatched or
        non-finite inputs, or samples that do not determine the expansion
        (rank-deficient design matrix, e.g. duplicated members).
    """
    x = _as_xi(xi)
    n, k = x.shape
    order = _check_int("order", order, 0)
    y = np.asarray(outputs)
    if y.ndim < 1 or y.shape[0] != n:
        raise InputError(f"outputs: expected leading axis of {n} members, got shape {y.shape}")
    if not np.issubdtype(y.dtype, np.number) or np.issubdtype(y.dtype, np.complexfloating):
        raise InputError(f"outputs: expected real numbers, got dtype {y.dtype}")
    bad = np.size(y) - int(np.count_nonzero(np.isfinite(y)))
    if bad:
        raise InputError(f"outputs: {bad} non-finite values")
    p1 = n_terms(k, order)
    if n < p1:
        raise InputError(
            f"fit_pce: {n} ensemble members for {p1} polynomial terms "
            f"(k={k}, order={order}); need n >= {p1}"
        )
    indices = multi_indices(k, order)
    a = _design(x, indices)
    rank = int(np.linalg.matrix_rank(a))
    if rank < p1:
        raise InputError(
            f"fit_pce: design matrix has rank {rank} < {p1} polynomial terms; "
            "the samples do not determine the expansion (duplicated or degenerate members?)"
        )
    q, r = np.linalg.qr(a)  # reduced: q (n, P+1), r (P+1, P+1)
    y2 = y.reshape(n, -1)
    m = y2.shape[1]
    coef = np.empty((p1, m), dtype=np.float64)
    step = max(1, _BLOCK_ELEMENTS // n)
    for s in range(0, m, step):
        block = np.asarray(y2[:, s : s + step], dtype=np.float64)
        coef[:, s : s + step] = solve_triangular(r, q.T @ block, lower=False)
    return PCE(
        order=order,
        indices=indices,
        coef=coef.reshape(p1, *y.shape[1:]),
        priors=None if transform is None else tuple(transform),
    )


@dataclass(frozen=True, eq=False)
class HoldoutError:
    """Relative hold-out error ``||pred - true|| / ||true||`` (Frobenius norms).

    Norms run over members and output cells. Where the reference norm is zero
    (e.g. a step before any water arrives, or an empty mask) the relative error
    is undefined and reported as NaN.

    Parameters
    ----------
    overall : float
        Over all members, steps and cells (dimensionless).
    per_step : ndarray of float64, shape (T,)
        Per index of the first output axis (the time step for (n, T, ny, nx)).
    masked_overall : float or None
        The same restricted to the mask's cells; None without a mask.
    masked_per_step : ndarray of float64, shape (T,), or None
        Per-step error restricted to the mask; None without a mask.
    """

    overall: float
    per_step: npt.NDArray[np.float64]
    masked_overall: float | None = None
    masked_per_step: npt.NDArray[np.float64] | None = None


def _ratio(num: npt.NDArray[np.float64], den: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    out = np.full(np.shape(num), np.nan, dtype=np.float64)
    np.divide(np.sqrt(num), np.sqrt(den), out=out, where=den > 0)
    return out


def holdout_error(
    pce: PCE,
    xi_test: npt.ArrayLike,
    outputs_test: npt.ArrayLike,
    *,
    mask: npt.ArrayLike | None = None,
) -> HoldoutError:
    """Relative error of an expansion on members not used to fit it.

    Parameters
    ----------
    pce : PCE
        The fitted expansion; ``pce.output_shape`` must be ``(T, ...)`` with at
        least one axis.
    xi_test : array_like, shape (n, k)
        Standard-normal coordinates of the hold-out members.
    outputs_test : array_like, shape (n, T, ...)
        Their model outputs, in the output's units.
    mask : array_like of bool, optional
        Cells to score separately, broadcastable to ``(T, ...)``: e.g. an
        (ny, nx) mask of always-wet cells, or a (T, ny, nx) wet/dry-edge mask.

    Returns
    -------
    HoldoutError

    Raises
    ------
    swarm.errors.InputError
        Mismatched shapes, a scalar output per member, or a non-boolean mask.
    """
    x = _as_xi(xi_test, pce.n_params, "xi_test")
    y = np.asarray(outputs_test, dtype=np.float64)
    if y.shape != (x.shape[0], *pce.output_shape):
        raise InputError(
            f"outputs_test: expected shape {(x.shape[0], *pce.output_shape)}, got {y.shape}"
        )
    if y.ndim < 2:
        raise InputError("outputs_test: need at least one axis per member (reshape to (n, 1))")
    steps = y.shape[1]
    diff = pce.evaluate(x) - y
    num_cells = np.sum(diff * diff, axis=0).reshape(steps, -1)  # (T, cells)
    den_cells = np.sum(y * y, axis=0).reshape(steps, -1)
    per_step = _ratio(num_cells.sum(axis=1), den_cells.sum(axis=1))
    overall = float(_ratio(num_cells.sum(), den_cells.sum()))
    if mask is None:
        return HoldoutError(overall=overall, per_step=per_step)
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise InputError(f"mask: expected a boolean array, got dtype {m.dtype}")
    try:
        mb = np.broadcast_to(m, y.shape[1:]).reshape(steps, -1)
    except ValueError as exc:
        raise InputError(f"mask: shape {m.shape} does not broadcast to {y.shape[1:]}") from exc
    mnum = np.where(mb, num_cells, 0.0)
    mden = np.where(mb, den_cells, 0.0)
    return HoldoutError(
        overall=overall,
        per_step=per_step,
        masked_overall=float(_ratio(mnum.sum(), mden.sum())),
        masked_per_step=_ratio(mnum.sum(axis=1), mden.sum(axis=1)),
    )
