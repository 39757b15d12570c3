"""Gaussian priors of the flood-model parameters and ensemble sampling.

Each uncertain parameter ``alpha_k`` (a Manning coefficient, a rain rate, ...)
has an independent Gaussian prior ``alpha_k ~ N(mean_k, std_k**2)`` (paper,
sec. IV.A). The polynomial chaos works on the standardised variables
``xi_k = (alpha_k - mean_k) / std_k ~ N(0, 1)`` (dimensionless), which
:func:`to_xi` and :func:`from_xi` convert to and from. :func:`sample_priors` draws an ensemble by Latin hypercube sampling (default)
or plain Monte Carlo.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
import numpy.typing as npt
from scipy.stats import norm, qmc

from swarm.errors import InputError

__all__ = ["SAMPLING_METHODS", "Prior", "SamplingMethod", "from_xi", "sample_priors", "to_xi"]

SamplingMethod: TypeAlias = Literal["lhs", "random"]
#: The methods :func:`sample_priors` understands.
SAMPLING_METHODS: tuple[SamplingMethod, ...] = ("lhs", "random")


@dataclass(frozen=True)
class Prior:
    """Independent Gaussian prior of one model parameter.

    Parameters
    ----------
    name : str
        Parameter name, e.g. ``"manning_n"``; non-empty.
    mean : float
        Prior mean, in ``unit``.
    std : float
        Prior standard deviation, in ``unit``; finite and > 0.
    unit : str
        Physical unit of the parameter, e.g. ``"s m^-1/3"`` or ``"mm h^-1"``
        (free text, stored with the coefficient database).

    Raises
    ------
    swarm.errors.InputError
        Empty name, non-finite mean, or a standard deviation that is not
        finite and positive.
    """

    name: str
    mean: float
    std: float
    unit: str

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"prior name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.unit, str):
            raise InputError(f"prior {self.name!r}: unit must be a string, got {self.unit!r}")
        if not math.isfinite(self.mean):
            raise InputError(f"prior {self.name!r}: mean must be finite, got {self.mean}")
        if not (math.isfinite(self.std) and self.std > 0.0):
            raise InputError(f"prior {self.name!r}: std must be finite and > 0, got {self.std}")
        # Store plain floats, whatever numeric type was given.
        object.__setattr__(self, "mean", float(self.mean))
        object.__setattr__(self, "std", float(self.std))


def _moments(priors: Sequence[Prior]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Means and standard deviations of ``priors``, each shape (k,)."""
    if len(priors) == 0:
        raise InputError("priors: need at least one prior")
    for p in priors:
        if not isinstance(p, Prior):
            raise InputError(f"priors: expected Prior instances, got {type(p).__name__}")
    names = [p.name for p in priors]
    if len(set(names)) != len(names):
        raise InputError(f"priors: parameter names must be unique, got {names}")
    mean = np.array([p.mean for p in priors], dtype=np.float64)
    std = np.array([p.std for p in priors], dtype=np.float64)
    return mean, std


def _as_samples(name: str, values: npt.ArrayLike, k: int) -> npt.NDArray[np.float64]:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != k:
        raise InputError(f"{name}: expected shape (n, {k}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains non-finite values")
    return arr


def to_xi(priors: Sequence[Prior], params: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Standardise physical parameters: ``xi = (alpha - mean) / std``.

    Parameters
    ----------
    priors : sequence of Prior, length k
    params : array_like, shape (n, k)
        Parameters in the priors' physical units.

    Returns
    -------
    ndarray of float64, shape (n, k)
        Standard-normal coordinates (dimensionless).
    """
    mean, std = _moments(priors)
    return (_as_samples("params", params, len(priors)) - mean) / std


def from_xi(priors: Sequence[Prior], xi: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Physical parameters from standard-normal coordinates: ``alpha = mean + std * xi``.

    Parameters
    ----------
    priors : sequence of Prior, length k
    xi : array_like, shape (n, k)
        Standard-normal coordinates (dimensionless).

    Returns
    -------
    ndarray of float64, shape (n, k)
        Parameters in the priors' physical units.
    """
    mean, std = _moments(priors)
    return mean + std * _as_samples("xi", xi, len(priors))


def sample_priors(
    priors: Sequence[Prior],
    n: int,
    *,
    seed: int,
    method: SamplingMethod = "lhs",
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Draw an ensemble of ``n`` parameter vectors from independent Gaussian priors.

    ``"lhs"`` draws a scrambled Latin hypercube ``u`` in ``(0, 1)^k`` with
    :class:`scipy.stats.qmc.LatinHypercube` (each of the ``n`` equal-probability
    strata ``[i/n, (i+1)/n)`` of every dimension holds exactly one sample) and
    maps it through the standard-normal quantile function, ``xi = Phi^-1(u)``.
    ``"random"`` draws ``xi`` i.i.d. standard normal.

    Parameters
    ----------
    priors : sequence of Prior, length k
        Priors of the k parameters, in column order.
    n : int
        Ensemble size, >= 1.
    seed : int
        Seed of :func:`numpy.random.default_rng`; the same seed, ``n``, priors
        and method give the same samples.
    method : {"lhs", "random"}
        Sampling method.

    Returns
    -------
    params : ndarray of float64, shape (n, k)
        Parameters in physical units, ``mean + std * xi``.
    xi : ndarray of float64, shape (n, k)
        The same samples as standard-normal coordinates (dimensionless).

    Raises
    ------
    swarm.errors.InputError
        ``n < 1``, no priors, duplicate names or an unknown method.
    """
    mean, std = _moments(priors)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise InputError(f"n: ensemble size must be an integer >= 1, got {n!r}")
    if method not in SAMPLING_METHODS:
        raise InputError(f"method: expected one of {SAMPLING_METHODS}, got {method!r}")
    k = len(priors)
    rng = np.random.default_rng(seed)
    if method == "lhs":
        u = qmc.LatinHypercube(d=k, rng=rng).random(int(n))
        # u is in [0, 1); keep it off 0 so the quantile stays finite. The clip
        # moves a sample by at most 2**-53, far inside its stratum.
        tiny = np.finfo(np.float64).eps
        u = np.clip(u, tiny, 1.0 - tiny)
        xi = np.asarray(norm.ppf(u), dtype=np.float64)
    else:
        xi = rng.standard_normal((int(n), k))
    return mean + std * xi, xi
