"""The flood model against analytic cases and its invariants."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.flood import Cloud, FloodSetup, canyon, load_scenario, rain_rate, run_flood


def _uniform_rain(rate_mm_h: float) -> tuple[Cloud, ...]:
    """A cloud so wide that the rain is uniform to < 1e-6 over a few km."""
    return (Cloud(x_m=0.0, y_m=0.0, spread_m=1e7, rate_mm_h=rate_mm_h),)


def test_mass_is_conserved_on_the_canyon() -> None:
    ter = canyon(50, 50)
    r = run_flood(
        FloodSetup(
            z=ter.z, dx=ter.dx, dy=ter.dy, manning=0.03, clouds=(Cloud(1000, 750, 300, 290),)
        )
    )
    b = r.budget
    assert b["rain"] > 0 and b["outflow"] > 0  # water falls and leaves through the west edge
    assert abs(b["mass_error"]) < 1e-3
    assert abs(b["rain"] - b["outflow"] - b["storage_final"]) / b["rain"] < 1e-9


def test_mass_is_conserved_with_infiltration_and_a_moving_cloud() -> None:
    ter = canyon(40, 30)
    r = run_flood(
        FloodSetup(
            z=ter.z,
            dx=ter.dx,
            dy=ter.dy,
            manning=0.04,
            clouds=(Cloud(500, 600, 250, 200, vx_m_s=0.5, vy_m_s=0.1), Cloud(1500, 900, 200, 100)),
            infiltration_mm_h=20.0,
        )
    )
    b = r.budget
    assert b["infiltrated"] > 0
    assert abs(b["mass_error"]) < 1e-9


def test_depth_is_never_negative_on_rough_terrain() -> None:
    rng = np.random.default_rng(3)
    z = rng.uniform(0, 5, size=(40, 40))
    r = run_flood(
        FloodSetup(
            z=z,
            dx=10.0,
            dy=10.0,
            manning=0.02,
            clouds=(Cloud(200, 200, 80, 500),),
            duration_s=900,
            output_dt_s=90,
            boundary={"west": "outflow", "east": "outflow", "north": "outflow", "south": "outflow"},
        )
    )
    assert (r.depth >= 0).all()
    assert np.isfinite(r.vx).all() and np.isfinite(r.vy).all()
    assert abs(r.budget["mass_error"]) < 1e-9


def test_tilted_plane_reaches_the_manning_sheet_flow_depth() -> None:
    """Uniform rain r on a plane of slope S draining west: at steady state the
    unit discharge at distance L from the closed east edge is q = r L and the
    depth is h = (q n / sqrt(S))^(3/5) (Manning, wide sheet)."""
    nx, dx, slope, n, rate = 50, 10.0, 0.01, 0.03, 100.0
    x = (np.arange(nx) + 0.5) * dx
    z = np.tile(slope * x, (3, 1))
    r = run_flood(
        FloodSetup(
            z=z,
            dx=dx,
            dy=dx,
            manning=n,
            clouds=_uniform_rain(rate),
            duration_s=4 * 3600,
            output_dt_s=1800,
            boundary={"west": "outflow", "east": "closed", "north": "closed", "south": "closed"},
            s_min=slope,
        )
    )
    rain = rate / 1000 / 3600
    depth = r.depth[-1, 1]
    # steady: the last two outputs agree
    assert np.abs(r.depth[-1] - r.depth[-2]).max() < 1e-4
    # compare away from the ends: near the closed east edge (L of a few cells)
    # the first-order O(dx) offset between a cell's depth and its outflow face
    # dominates; the continuum solution is taken at the cell centre
    j = np.arange(5, nx - 15)
    q = rain * (nx * dx - x[j])
    expected = (q * n / np.sqrt(slope)) ** 0.6
    assert depth[j] == pytest.approx(expected, rel=0.03)
    # and the outflow matches the rain on the plane
    assert r.budget["outflow"] == pytest.approx(
        r.budget["rain"] - r.budget["storage_final"], rel=1e-9
    )


def test_a_free_overfall_draws_the_edge_down_to_critical_depth() -> None:
    """The tilted plane above with a free overfall instead of normal-depth outflow: at
    steady state the edge cell passes q = r L at about critical flow, h_c = (q^2 / g)^(1/3),
    below the sheet's normal depth there (subcritical, Froude about 0.6). The steady edge
    state solves q = (u + 2c)^3 / 27g with q = h u, whose root at Froude 1 is double: the
    edge cell's depth, half a cell from the brink, is within 15 % of h_c (1.12 h_c here;
    a real brink is at 0.715 h_c, critical depth 3 to 4 h_c upstream of it)."""
    nx, dx, slope, n, rate = 50, 10.0, 0.01, 0.03, 100.0
    x = (np.arange(nx) + 0.5) * dx
    z = np.tile(slope * x, (3, 1))
    r = run_flood(
        FloodSetup(
            z=z, dx=dx, dy=dx, manning=n, clouds=_uniform_rain(rate), duration_s=4 * 3600,
            output_dt_s=1800,
            boundary={"west": "overfall", "east": "closed", "north": "closed", "south": "closed"},
        )
    )  # fmt: skip
    assert np.abs(r.depth[-1] - r.depth[-2]).max() < 1e-4
    q = rate / 1000 / 3600 * nx * dx
    h_c = (q * q / 9.81) ** (1 / 3)
    h_normal = (q * n / np.sqrt(slope)) ** 0.6
    assert r.depth[-1, 1, 0] == pytest.approx(h_c, rel=0.15)
    assert r.depth[-1, 1, 0] < 0.85 * h_normal
    # upstream, the sheet is back at its normal depth
    j = np.arange(10, nx - 15)
    expected = (rate / 1000 / 3600 * (nx * dx - x[j]) * n / np.sqrt(slope)) ** 0.6
    assert r.depth[-1, 1, j] == pytest.approx(expected, rel=0.03)
    assert abs(r.budget["mass_error"]) < 1e-9


def test_the_overfall_flux_is_the_dry_bed_riemann_solution() -> None:
    """q at the edge for a cell (h, u) against dry ground: Ritter's 8/27 sqrt(g) h^1.5 for
    still water, critical flow sqrt(g h^3) at Froude 1, the cell's own h u beyond, none
    when the water moves inwards faster than 2 sqrt(g h)."""
    from swarm.flood._kernels import overfall_q

    g, h = 9.81, 0.8
    c = np.sqrt(g * h)
    assert overfall_q(h, 0.0) == pytest.approx(8 / 27 * np.sqrt(g) * h**1.5, rel=1e-12)
    assert overfall_q(h, c) == pytest.approx(np.sqrt(g * h**3), rel=1e-12)
    assert overfall_q(h, 1.5 * c) == pytest.approx(h * 1.5 * c, rel=1e-12)
    assert overfall_q(h, -2.0 * c) == 0.0 and overfall_q(0.0, 1.0) == 0.0
    # the sonic state of the rarefaction fan: c* = (u + 2c) / 3, q = c*^3 / g
    for u in np.linspace(-1.9 * c, 0.99 * c, 25):
        cs = (u + 2 * c) / 3
        assert overfall_q(h, u) == pytest.approx(cs**3 / g, rel=1e-12)
    qs = [overfall_q(h, u) for u in np.linspace(-2.5 * c, 2.0 * c, 200)]
    assert np.all(np.diff(qs) >= 0)  # never less for faster outward flow; continuous at c


def test_lake_at_rest_stays_at_rest() -> None:
    n = 40
    yy, xx = np.mgrid[0:n, 0:n]
    z = 0.15 * ((xx - 20) ** 2 + (yy - 20) ** 2) ** 0.5 + 0.3 * np.sin(xx / 3.0)
    eta = 2.0
    h0 = np.maximum(eta - z, 0.0)
    assert (h0 > 0).sum() > 100 and (h0 == 0).sum() > 100  # a lake with dry banks
    r = run_flood(
        FloodSetup(
            z=z, dx=5.0, dy=5.0, manning=0.03, clouds=(), h0=h0, duration_s=1800, output_dt_s=300,
            boundary={"west": "closed", "east": "closed", "north": "closed", "south": "closed"},
        )
    )  # fmt: skip
    assert np.abs(r.depth - h0).max() < 1e-9
    assert np.abs(r.vx).max() < 1e-9 and np.abs(r.vy).max() < 1e-9


def test_symmetric_problem_gives_symmetric_flood() -> None:
    ter = canyon(40, 30)  # symmetric about the valley axis (north-south mirror)
    assert np.array_equal(ter.z, ter.z[::-1])
    r = run_flood(
        FloodSetup(
            z=ter.z, dx=ter.dx, dy=ter.dy, manning=0.03,
            clouds=(Cloud(1000, 750, 300, 290),),  # on the axis (y = 1500 / 2)
        )
    )  # fmt: skip
    d = r.depth[-1]
    assert d.max() > 0.05
    assert np.abs(d - d[::-1]).max() < 1e-9 * d.max()
    assert np.abs(r.vy[-1] + r.vy[-1][::-1]).max() < 1e-9  # vy flips sign in the mirror
    assert np.abs(r.vx[-1] - r.vx[-1][::-1]).max() < 1e-9


def test_outputs_are_on_the_time_grid() -> None:
    ter = canyon(20, 20)
    r = run_flood(
        FloodSetup(
            z=ter.z, dx=ter.dx, dy=ter.dy, manning=0.03, clouds=(Cloud(1000, 750, 300, 290),)
        )
    )
    assert np.allclose(r.times_s, np.arange(1, 21) * 90.0)
    assert r.depth.shape == r.vx.shape == r.vy.shape == r.flooded.shape == (20, 20, 20)
    assert np.array_equal(r.flooded, r.depth > 0.01)
    # rain keeps falling: stored water grows over the first steps
    assert r.depth[1].sum() > r.depth[0].sum()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"clouds": (Cloud(0, 0, 100, -5),)}, "rain rate"),
        ({"manning": 0.0}, "manning"),
        ({"manning": -0.01}, "manning"),
        ({"z": np.zeros((2, 10))}, "3x3"),
        ({"z": np.where(np.eye(10) > 0, np.nan, 0.0)}, "no-data"),
        ({"dx": 0.0}, "dx"),
        ({"output_dt_s": 5000.0}, "output_dt_s"),
        ({"boundary": {"west": "wall"}}, "boundary.west"),
        ({"boundary": {"up": "closed"}}, "unknown boundary"),
        ({"infiltration_mm_h": -1.0}, "infiltration"),
        ({"rain_factor": np.ones((10, 9))}, "rain_factor shape"),
        ({"rain_factor": np.full((10, 10), -0.5)}, "rain_factor must be finite and >= 0"),
        ({"rain_factor": np.full((10, 10), np.inf)}, "rain_factor must be finite and >= 0"),
        ({"froude_max": -1.0}, "froude_max must be >= 0"),
        ({"froude_max": np.nan}, "froude_max must be >= 0"),
    ],
)
def test_bad_setups_raise_input_error(change: dict[str, object], message: str) -> None:
    base: dict[str, object] = {
        "z": np.zeros((10, 10)),
        "dx": 10.0,
        "dy": 10.0,
        "manning": 0.03,
        "clouds": (Cloud(50, 50, 20, 10),),
    }
    base.update(change)
    with pytest.raises(InputError, match=message):
        run_flood(FloodSetup(**base))  # type: ignore[arg-type]


def _canyon_setup(**change: object) -> FloodSetup:
    ter = canyon(30, 24)
    base = FloodSetup(
        z=ter.z, dx=ter.dx, dy=ter.dy, manning=0.03, clouds=(Cloud(1000, 750, 300, 290),),
        duration_s=540.0,
    )  # fmt: skip
    return replace(base, **change)  # type: ignore[arg-type]


@pytest.mark.parametrize("moving", [False, True])
def test_a_rain_factor_of_one_is_bit_identical_to_none(moving: bool) -> None:
    clouds = (Cloud(1000, 750, 300, 290, vx_m_s=0.4 if moving else 0.0),)
    a = run_flood(_canyon_setup(clouds=clouds))
    b = run_flood(_canyon_setup(clouds=clouds, rain_factor=np.ones((24, 30))))
    for name in ("depth", "vx", "vy"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.budget == b.budget and a.steps == b.steps


def test_a_rain_factor_of_two_doubles_the_rain() -> None:
    one = run_flood(_canyon_setup())
    two = run_flood(_canyon_setup(rain_factor=np.full((24, 30), 2.0)))
    assert two.budget["rain"] == pytest.approx(2.0 * one.budget["rain"], rel=1e-9)
    assert abs(two.budget["mass_error"]) < 1e-9
    # what the model rains is what rain_rate says: the clouds at the cell centres, times the factor
    half = np.ones((24, 30))
    half[:, :15] = 0.5
    rate = rain_rate(_canyon_setup(rain_factor=half), 0.0)
    full = rain_rate(_canyon_setup(), 0.0)
    assert np.allclose(rate, full * half, rtol=1e-12) and full.max() == pytest.approx(290, rel=0.02)


def test_a_scenario_passes_its_rain_factor_on() -> None:
    sc = load_scenario("canyon")
    f = np.full(sc.terrain.shape, 1.5)
    assert sc.setup().rain_factor is None
    assert replace(sc, rain_factor=f).setup({"rain_rate": 200.0}).rain_factor is f


def test_flood_map_feeds_the_coverage_planner() -> None:
    from swarm.flood import flood_map
    from swarm.routing import plan_coverage

    ter = canyon(50, 50)
    r = run_flood(
        FloodSetup(
            z=ter.z, dx=ter.dx, dy=ter.dy, manning=0.03, clouds=(Cloud(1000, 750, 300, 290),)
        )
    )
    fm = flood_map(r, ter, water_depth_m=0.1)
    assert fm.n_flooded == int((r.flooded[-1] & ~(r.depth[-1] > 0.1)).sum()) > 50
    assert fm.water.sum() == int((r.depth[-1] > 0.1).sum())
    assert fm.cell_size_m == pytest.approx((40.0, 30.0))
    lon, lat = fm.to_lonlat(np.array([25.0]), np.array([25.0]))
    assert -120 < lon[0] < -116 and 33 < lat[0] < 36  # UTM 11N placement
    plan = plan_coverage(fm, k=5, seed=0)
    assert plan.continuous.coverage_pct >= plan.discrete.coverage_pct


def _steep_plane(froude_max: float) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Heavy rain on a smooth plane of slope 0.3: supercritical sheet flow (Manning:
    Fr = h^(1/6) sqrt(S) / (n sqrt(g)), about 5 at the outlet)."""
    nx, dx, slope, n = 40, 10.0, 0.3, 0.012
    z = np.tile(slope * (np.arange(nx) + 0.5) * dx, (3, 1))
    r = run_flood(
        FloodSetup(
            z=z, dx=dx, dy=dx, manning=n, clouds=_uniform_rain(300.0), duration_s=1800,
            output_dt_s=900, s_min=slope, froude_max=froude_max,
            boundary={"west": "outflow", "east": "closed", "north": "closed", "south": "closed"},
        )
    )  # fmt: skip
    return r.depth[-1, 1], r.vx[-1, 1], r.budget


def test_the_froude_limit_keeps_a_steep_sheet_flow_at_most_critical() -> None:
    h0, v0, _ = _steep_plane(0.0)
    h1, v1, budget = _steep_plane(1.0)
    wet = slice(1, 35)  # the interior (the outflow face is Manning's, not the limited one)
    fr0 = np.abs(v0[wet]) / np.sqrt(9.81 * h0[wet])
    fr1 = np.abs(v1[wet]) / np.sqrt(9.81 * h1[wet])
    assert fr0.max() > 2.0  # without the limit the flow is supercritical
    assert fr1.max() <= 1.0 + 0.05  # with it, at most critical (face vs centre depth: 5 %)
    assert (h1[wet] > h0[wet]).all()  # slower flow, deeper sheet
    assert abs(budget["mass_error"]) < 1e-9  # and the water is all there


def test_no_froude_limit_is_the_default_and_a_limit_binds_only_above_it() -> None:
    """A limit no face reaches changes nothing, to the bit."""
    a = run_flood(_canyon_setup())
    b = run_flood(_canyon_setup(froude_max=1e6))
    assert FloodSetup.froude_max == 0.0
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.vx, b.vx)
