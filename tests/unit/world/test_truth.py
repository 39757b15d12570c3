"""The world's truth with model error: the spec, the fine grid, the rain perturbation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.flood import Scenario, load_scenario, run_flood
from swarm.pce.build import scenario_grid
from swarm.world.truth import (
    TruthSpec,
    gaussian_random_field,
    refine_bilinear,
    truth_grid,
    truth_setup,
)


@pytest.fixture(scope="module")
def canyon() -> Scenario:
    return load_scenario("canyon")


def _nominal(sc: Scenario) -> np.ndarray:
    return np.array([p.mean for p in sc.priors])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"kind": "nature"}, "truth.kind"),
        ({"refine": 0}, "truth.refine"),
        ({"refine": 1.5}, "truth.refine must be an integer"),
        ({"rain_sigma": -0.1}, "truth.rain_sigma"),
        ({"rain_sigma": float("nan")}, "truth.rain_sigma"),
        ({"rain_corr_m": 0.0}, "truth.rain_corr_m"),
        ({"seed_salt": -1}, "truth.seed_salt"),
    ],
)
def test_bad_specs_name_the_field(change: dict[str, object], message: str) -> None:
    with pytest.raises(InputError, match=message):
        TruthSpec(**change)  # type: ignore[arg-type]


def test_same_model_is_the_scenario_setup_itself(canyon: Scenario) -> None:
    p = _nominal(canyon) * 1.1
    got = truth_setup(canyon, p, TruthSpec(kind="same-model", refine=3), seed=5)
    want = canyon.setup(dict(zip(canyon.parameter_names, p, strict=True)))
    assert got.rain_factor is None and got.dx == want.dx and got.clouds == want.clouds
    assert np.array_equal(got.z, want.z) and np.array_equal(got.manning, want.manning)
    assert truth_grid(canyon, TruthSpec(kind="same-model")) == scenario_grid(canyon)
    with pytest.raises(InputError, match="params: expected 4"):
        truth_setup(canyon, p[:3], TruthSpec(), seed=0)


def test_the_fine_grid_keeps_extent_corner_and_crs(canyon: Scenario) -> None:
    coarse, fine = scenario_grid(canyon), truth_grid(canyon, TruthSpec(refine=2))
    assert fine.shape == (2 * coarse.ny, 2 * coarse.nx)
    assert fine.extent_m == coarse.extent_m and fine.origin == coarse.origin
    assert fine.crs == coarse.crs and fine.dy_m == coarse.dy_m / 2 < 0
    s = truth_setup(canyon, _nominal(canyon), TruthSpec(refine=2), seed=0)
    assert s.z.shape == fine.shape and (s.dx, s.dy) == fine.spacing
    # Manning by the coarse cell, the boundaries, clouds and time grid unchanged
    m = canyon.setup().manning
    assert np.array_equal(np.asarray(s.manning)[::2, ::2], m)
    assert np.array_equal(np.asarray(s.manning)[1::2, 1::2], m)
    assert s.boundary == canyon.boundary and s.clouds == canyon.setup().clouds
    assert (s.duration_s, s.output_dt_s) == (canyon.duration_s, canyon.output_dt_s)


def test_bilinear_refinement_is_exact_on_a_plane_up_to_the_edges() -> None:
    rows, cols = np.mgrid[0:6, 0:8].astype(float)
    plane = 3.0 + 0.5 * cols - 0.25 * rows  # cell units, centres at integers
    fine = refine_bilinear(plane, 3)
    fr, fc = np.mgrid[0:18, 0:24] / 3.0 + 1 / 6 - 0.5
    assert np.allclose(fine, 3.0 + 0.5 * fc - 0.25 * fr, atol=1e-12)
    assert np.array_equal(refine_bilinear(plane, 1), plane)


def test_the_rain_factor_is_seeded_and_keeps_the_total_rain(canyon: Scenario) -> None:
    p = _nominal(canyon)
    a = truth_setup(canyon, p, TruthSpec(), seed=3).rain_factor
    b = truth_setup(canyon, p, TruthSpec(), seed=3).rain_factor
    c = truth_setup(canyon, p, TruthSpec(), seed=4).rain_factor
    d = truth_setup(canyon, p, TruthSpec(seed_salt=1), seed=3).rain_factor
    assert a is not None and b is not None and c is not None and d is not None
    assert np.array_equal(a, b) and not np.allclose(a, c) and not np.allclose(a, d)
    assert a.min() > 0 and 0.1 < np.std(np.log(a)) < 0.5  # sigma 0.3, over a few patches
    moving = replace(canyon.clouds[0], vx_m_s=0.5, vy_m_s=-0.2)
    for sc in (canyon, replace(canyon, clouds=(moving,))):
        short = truth_setup(replace(sc, duration_s=270.0), p, TruthSpec(), seed=3)
        with_f = run_flood(short).budget["rain"]
        without = run_flood(replace(short, rain_factor=None)).budget["rain"]
        # measured 3e-15 (static cloud) and 9e-9 (moving: a midpoint sum over 5 s)
        assert abs(with_f / without - 1) < 1e-6


def test_the_random_field_has_its_correlation_length() -> None:
    rng = np.random.default_rng(11)
    corr_m, h = 400.0, 25.0
    lags = np.arange(0, 41)
    prod = np.zeros(lags.size)
    sq = []
    for _ in range(8):
        g = gaussian_random_field((240, 240), (h, h), corr_m, rng)
        sq.append(np.mean(g * g))
        for k, lag in enumerate(lags):  # along both axes
            prod[k] += np.mean(g[:, : 240 - lag] * g[:, lag:]) + np.mean(g[: 240 - lag] * g[lag:])
    rho = prod / prod[0]
    use = (rho > 0.2) & (lags > 0)
    r = lags[use] * h
    # rho = exp(-r^2 / (2 L^2)): least squares of -2 ln rho = r^2 / L^2 through the origin
    fit = np.sqrt((r**4).sum() / (r * r * -2 * np.log(rho[use])).sum())
    assert fit == pytest.approx(corr_m, rel=0.3)  # measured 419 m for 400 m
    assert np.mean(sq) == pytest.approx(1.0, abs=0.2)  # standardised
    # not periodic across the map: the two edges are no more alike than any far pair
    fields = [gaussian_random_field((40, 200), (h, h), corr_m, rng) for _ in range(20)]
    edge = sum(float(np.sum(g[:, 0] ** 2)) for g in fields)
    far = sum(float(np.sum(g[:, 0] * g[:, -1])) for g in fields) / edge
    near = sum(float(np.sum(g[:, 0] * g[:, 1])) for g in fields) / edge
    assert abs(far) < 0.4 and near > 0.95  # periodic, the edges would be neighbours (~0.998)


def test_a_refined_canyon_is_close_to_but_not_the_coarse_model(canyon: Scenario) -> None:
    p = _nominal(canyon)
    coarse = run_flood(canyon.setup())
    ny, nx = canyon.terrain.shape
    for spec in (TruthSpec(rain_sigma=0.0), TruthSpec()):
        fine = run_flood(truth_setup(canyon, p, spec, seed=0))
        assert fine.depth.shape[1:] == (2 * ny, 2 * nx)
        back = fine.depth[14].reshape(ny, 2, nx, 2).mean(axis=(1, 3))
        rel = np.linalg.norm(back - coarse.depth[14]) / np.linalg.norm(coarse.depth[14])
        # measured 2026-12-22: 0.069 with the finer grid alone, 0.153 with the rain perturbation
        assert 0.01 < rel < 0.3, rel
        assert abs(fine.budget["mass_error"]) < 1e-9
