"""The hidden truth of the simulated world, with model error (:func:`truth_setup`).

The ground estimates the flood with the scenario's model (:mod:`swarm.flood`) on
the scenario's grid. If the world ran that same model on that same grid, the
estimate would never meet model error. With ``TruthSpec(kind="model-error")``
(the default) the world's flood differs in two ways:

Grid
    ``refine`` x ``refine`` cells per scenario cell: the same extent, CRS and
    outer corner, cell size divided by ``refine``. The bed is the scenario's,
    bilinear between its cell centres at the fine cell centres (linear from
    the two edge cells in the outer half cell, not clamped: a clamped border
    would halve the bed slope the outflow boundary sees); the Manning map is
    the coarse cell's value in each of its fine cells.
Rain
    The parametric clouds times a spatially correlated factor
    ``exp(rain_sigma * g)``: ``g`` a stationary Gaussian random field, mean
    0, SD 1, correlation ``exp(-r^2 / (2 rain_corr_m^2))`` at distance ``r``
    (white noise filtered by FFT on a padded grid, so the map is not periodic),
    seeded by ``(seed, seed_salt)``. The factor is then scaled so that the
    true cloud's total rain over the run (at the world's parameters) equals
    the parametric cloud's on the same grid: the truth's rain rate is the
    rate of the parametric cloud with the same total rain. Exact for static
    clouds; for moving ones the time integral is a midpoint sum over
    ``dt_max_s / 2`` steps.

What stays the same: the parametric clouds (centre, spread, rate, motion),
the boundaries, infiltration, the time grid and the numerics of the model.
``TruthSpec(kind="same-model")`` is the world before model error: the
scenario's model on its grid, ``scenario.setup(values)`` exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.flood.model import FloodSetup, rain_rate
from swarm.flood.scenario import Scenario
from swarm.pce.build import scenario_grid
from swarm.pce.grid import GridInfo

__all__ = [
    "TRUTH_KINDS",
    "TruthSpec",
    "gaussian_random_field",
    "refine_bilinear",
    "truth_grid",
    "truth_setup",
]

#: What the world's truth may be: the scenario's model with model error, or the same model.
TRUTH_KINDS = ("model-error", "same-model")


@dataclass(frozen=True)
class TruthSpec:
    """How the world's hidden flood differs from the ground's model (module docstring).

    Parameters
    ----------
    kind : str
        ``"model-error"`` (a finer grid and a perturbed rain field) or
        ``"same-model"`` (the scenario's model on its grid; the other fields
        are then unused).
    refine : int
        Fine cells per scenario cell along each axis, >= 1.
    rain_sigma : float
        SD of the log of the rain factor, >= 0 (0: no rain perturbation).
    rain_corr_m : float
        Correlation length of the rain perturbation, m (> 0): the correlation
        is ``exp(-r^2 / (2 rain_corr_m^2))`` at distance ``r``.
    seed_salt : int
        Mixed with the world's seed for the rain perturbation (>= 0), so that
        it is independent of the other draws made from that seed.
    """

    kind: str = "model-error"
    refine: int = 2
    rain_sigma: float = 0.3
    rain_corr_m: float = 400.0
    seed_salt: int = 0x7275

    def __post_init__(self) -> None:
        if self.kind not in TRUTH_KINDS:
            raise InputError(
                f"truth.kind must be one of {', '.join(TRUTH_KINDS)}, got {self.kind!r}"
            )
        for name in ("refine", "seed_salt"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise InputError(f"truth.{name} must be an integer, got {v!r}")
        if self.refine < 1:
            raise InputError(f"truth.refine must be >= 1, got {self.refine}")
        if self.seed_salt < 0:
            raise InputError(f"truth.seed_salt must be >= 0, got {self.seed_salt}")
        if not (math.isfinite(self.rain_sigma) and self.rain_sigma >= 0):
            raise InputError(f"truth.rain_sigma must be finite and >= 0, got {self.rain_sigma}")
        if not (math.isfinite(self.rain_corr_m) and self.rain_corr_m > 0):
            raise InputError(f"truth.rain_corr_m must be finite and > 0 m, got {self.rain_corr_m}")


def truth_grid(scenario: Scenario, spec: TruthSpec) -> GridInfo:
    """The grid the truth runs on: the scenario's grid, ``spec.refine`` times finer per axis.

    Same extent, CRS and outer corner of cell (0, 0); the scenario's grid
    itself for ``kind="same-model"``.
    """
    g = scenario_grid(scenario)
    if spec.kind == "same-model" or spec.refine == 1:
        return g
    r = spec.refine
    return GridInfo(
        ny=g.ny * r, nx=g.nx * r, dx_m=g.dx_m / r, dy_m=g.dy_m / r, crs=g.crs, origin=g.origin
    )


def refine_bilinear(z: npt.ArrayLike, refine: int) -> NDArray[np.float64]:
    """A (ny, nx) cell-centred field at the centres of ``refine`` x ``refine`` sub-cells.

    Bilinear between the coarse cell centres; in the outer half cell, linear
    from the two edge cells (extrapolated, so the edge slope is kept).

    Returns
    -------
    ndarray (ny * refine, nx * refine)
    """
    a = np.asarray(z, dtype=np.float64)
    if a.ndim != 2 or min(a.shape) < 2:
        raise InputError(f"refine_bilinear: need a 2-D field of at least 2x2 cells, got {a.shape}")
    if refine < 1:
        raise InputError(f"refine must be >= 1, got {refine}")

    def axis(n: int) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        f = (np.arange(n * refine) + 0.5) / refine - 0.5  # fine centres in coarse cell units
        i0 = np.clip(np.floor(f), 0, n - 2).astype(np.intp)
        return i0, f - i0

    r0, v = axis(a.shape[0])
    c0, u = axis(a.shape[1])
    v, u = v[:, None], u[None, :]
    top = (1 - u) * a[np.ix_(r0, c0)] + u * a[np.ix_(r0, c0 + 1)]
    bottom = (1 - u) * a[np.ix_(r0 + 1, c0)] + u * a[np.ix_(r0 + 1, c0 + 1)]
    return (1 - v) * top + v * bottom


def gaussian_random_field(
    shape: tuple[int, int],
    spacing_m: tuple[float, float],
    corr_m: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """A stationary Gaussian random field on a grid: mean 0, SD 1, Gaussian correlation.

    The correlation at distance ``r`` is ``exp(-r^2 / (2 corr_m^2))``. White
    noise on a grid padded by the filter's reach on every side is convolved
    (FFT) with the Gaussian of SD ``corr_m / sqrt(2)`` (whose self-convolution
    is that correlation), cut at 4 SD (or at the map's size, whichever is
    smaller), and divided by the filter's norm.

    Parameters
    ----------
    shape : (ny, nx)
    spacing_m : (hx, hy)
        Cell width along the columns and height along the rows, m.
    corr_m : float
        Correlation length, m (> 0).
    rng : numpy.random.Generator

    Returns
    -------
    ndarray (ny, nx)
    """
    ny, nx = (int(v) for v in shape)
    hx, hy = (float(v) for v in spacing_m)
    if ny < 1 or nx < 1 or not (hx > 0 and hy > 0) or not corr_m > 0:
        raise InputError(f"gaussian_random_field: bad grid {shape}, {spacing_m} or length {corr_m}")
    s = corr_m / math.sqrt(2.0)
    reach = min(4.0 * s, max(nx * hx, ny * hy))
    px, py = math.ceil(reach / hx), math.ceil(reach / hy)
    big_y, big_x = ny + 2 * py + 1, nx + 2 * px + 1
    # the filter on the padded grid, offsets wrapped around (FFT convolution is circular;
    # the padding keeps the wrapped noise out of the map)
    oy = np.minimum(np.arange(big_y), big_y - np.arange(big_y)) * hy
    ox = np.minimum(np.arange(big_x), big_x - np.arange(big_x)) * hx
    ky = np.where(oy <= py * hy, np.exp(-(oy**2) / (2 * s * s)), 0.0)
    kx = np.where(ox <= px * hx, np.exp(-(ox**2) / (2 * s * s)), 0.0)
    kernel = ky[:, None] * kx[None, :]
    noise = rng.standard_normal((big_y, big_x))
    g = np.fft.irfft2(np.fft.rfft2(noise) * np.fft.rfft2(kernel), s=(big_y, big_x))
    return np.ascontiguousarray(g[:ny, :nx] / math.sqrt(float((kernel**2).sum())))


def _total_rain(setup: FloodSetup) -> NDArray[np.float64]:
    """Per cell, the time integral of the clouds' rain over the run, mm/h x s (no factor)."""
    base = replace(setup, rain_factor=None)
    if not any(c.vx_m_s or c.vy_m_s for c in setup.clouds):
        return rain_rate(base, 0.0) * setup.duration_s
    end = math.floor(setup.duration_s / setup.output_dt_s + 1e-9) * setup.output_dt_s
    dt = 0.5 * min(setup.dt_max_s, setup.output_dt_s)
    n = max(1, math.ceil(end / dt))
    dt = end / n
    total = np.zeros(np.asarray(setup.z).shape)
    for k in range(n):
        total += rain_rate(base, (k + 0.5) * dt) * dt
    return total


def truth_setup(
    scenario: Scenario, params: npt.ArrayLike, spec: TruthSpec, seed: int
) -> FloodSetup:
    """The model input of the world's hidden flood (module docstring).

    Parameters
    ----------
    scenario : Scenario
    params : array_like (k,)
        The uncertain parameters in physical units, in the scenario's prior order.
    spec : TruthSpec
    seed : int
        Seed of the rain perturbation (>= 0; mixed with ``spec.seed_salt``).

    Returns
    -------
    FloodSetup
        On :func:`truth_grid`'s grid; ``scenario.setup(values)`` itself for
        ``kind="same-model"``.

    Raises
    ------
    InputError
        ``params`` of the wrong length, a negative seed.
    """
    p = np.asarray(params, dtype=np.float64).reshape(-1)
    names = scenario.parameter_names
    if p.size != len(names):
        raise InputError(f"params: expected {len(names)} values ({', '.join(names)}), got {p.size}")
    coarse = scenario.setup({n: float(v) for n, v in zip(names, p, strict=True)})
    if spec.kind == "same-model":
        return coarse
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    r = spec.refine

    def nearest(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.repeat(np.repeat(a, r, axis=0), r, axis=1)

    manning = np.asarray(coarse.manning, dtype=np.float64)
    fine = replace(
        coarse,
        z=refine_bilinear(coarse.z, r),
        dx=coarse.dx / r,
        dy=coarse.dy / r,
        manning=nearest(manning) if manning.ndim == 2 else float(manning),
        h0=None if coarse.h0 is None else nearest(np.asarray(coarse.h0, dtype=np.float64)),
        rain_factor=None,
    )
    base = np.ones(fine.z.shape) if coarse.rain_factor is None else nearest(coarse.rain_factor)
    rng = np.random.default_rng([int(seed), int(spec.seed_salt)])
    g = gaussian_random_field(fine.z.shape, (fine.dx, fine.dy), spec.rain_corr_m, rng)
    factor = base * np.exp(spec.rain_sigma * g)
    total = _total_rain(fine)
    want, got = float((total * base).sum()), float((total * factor).sum())
    if got > 0:
        factor *= want / got
    return replace(fine, rain_factor=factor)
