"""The simulated world: flow interpolation, drifter advection, stranding, reads and their errors."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.flood import load_scenario
from swarm.pce.build import run_member
from swarm.world.model import World, WorldError, hidden_parameters
from swarm.world.truth import TruthSpec


@pytest.fixture(scope="module")
def world() -> World:
    return World("canyon", hidden_parameters(3, 4), first_step=5, seed=2)


def test_velocity_at_a_cell_centre_at_an_output_time_is_the_model_value(world: World) -> None:
    # the end of planning step s is the database's output step first + s
    s = 4
    tau = (s + 1) * world.step_s
    field = np.hypot(world.vx[world.first_step + s + 1], world.vy[world.first_step + s + 1])
    r, c = np.unravel_index(np.argmax(field), field.shape)
    x, y = (c + 0.5) * world.dx, (r + 0.5) * world.dy
    vx, vy = world.velocity(tau, x, y)
    assert vx == pytest.approx(world.vx[world.first_step + s + 1, r, c], abs=1e-12)
    assert vy == pytest.approx(world.vy[world.first_step + s + 1, r, c], abs=1e-12)


def test_read_is_within_its_bound_of_the_true_mean_velocity_and_repeatable(world: World) -> None:
    field = np.hypot(world.vx[10], world.vy[10])
    r, c = np.unravel_index(np.argmax(field), field.shape)
    d = world.drop("t-s1", "uav1", (c + 0.5) * world.dx, (r + 0.5) * world.dy, 300.0)
    read = world.read("t-s1", 360.0, 10.0)
    (x0, y0), (x1, y1) = world.position("t-s1", 350.0), world.position("t-s1", 360.0)
    true_v = ((x1 - x0) / 10.0, (y1 - y0) / 10.0)
    assert read.error_bound == (0.05, 0.05)  # 2 x 0.25 m over 10 s
    for got, want, b in zip(read.velocity, true_v, read.error_bound, strict=True):
        assert abs(got - want) <= b + 1e-12
    assert np.hypot(*true_v) > 0.05  # it really drifts here
    assert world.read("t-s1", 360.0, 10.0) == read  # the same answer after an outage
    assert d.track[0] == (300.0, d.x0_m, d.y0_m)
    assert world.drop("t-s1", "uav1", 0.0, 0.0, 0.0) is d  # a repeated drop changes nothing


def test_advection_matches_a_fine_integration(world: World) -> None:
    x, y = 600.0, 700.0  # the valley floor, afloat
    world.drop("t-s2", "uav1", x, y, 400.0)
    coarse = world.position("t-s2", 460.0)
    assert np.hypot(coarse[0] - x, coarse[1] - y) > 5.0  # it does drift
    fine = World.__new__(World)
    fine.__dict__.update(world.__dict__)
    fine.drifters = {}
    fine.dt_s = 0.25
    fine.drop("t-s2", "uav1", x, y, 400.0)
    assert np.hypot(*np.subtract(coarse, fine.position("t-s2", 460.0))) < 0.05


def test_bad_reads_are_typed_errors(world: World) -> None:
    world.drop("t-s3", "uav2", 100.0, 100.0, 500.0)
    with pytest.raises(WorldError, match="before its drop"):
        world.read("t-s3", 505.0, 10.0)
    with pytest.raises(WorldError, match="never dropped"):
        world.read("nobody", 505.0)
    with pytest.raises(WorldError, match="off the map"):
        world.drop("t-s4", "uav2", -5.0, 10.0, 0.0)
    with pytest.raises(InputError, match="window_s"):
        world.read("t-s3", 600.0, 0.0)


def _old_velocity(w: World, mission_s: float, x_m: float, y_m: float) -> tuple[float, float]:
    """The world's velocity before the truth had model error (kept as the reference)."""
    t = np.clip(w.flood_time(mission_s), 0.0, w.times_s[-1])
    i = int(np.clip(np.searchsorted(w.times_s, t) - 1, 0, w.times_s.size - 2))
    a = (t - w.times_s[i]) / (w.times_s[i + 1] - w.times_s[i])
    fy, fx = w.grid.fractional_cell(x_m, y_m)
    fx = np.clip(fx, 0.0, w.nx - 1.0)
    fy = np.clip(fy, 0.0, w.ny - 1.0)
    c0, r0 = min(int(fx), w.nx - 2), min(int(fy), w.ny - 2)
    u, v = fx - c0, fy - r0
    out = []
    for f in (w.vx, w.vy):
        vals = []
        for k in (i, i + 1):
            q = f[k, r0 : r0 + 2, c0 : c0 + 2]
            vals.append(
                (1 - v) * ((1 - u) * q[0, 0] + u * q[0, 1]) + v * ((1 - u) * q[1, 0] + u * q[1, 1])
            )
        out.append(float((1 - a) * vals[0] + a * vals[1]))
    return out[0], out[1]


@pytest.fixture(scope="module")
def same() -> World:
    return World("canyon", hidden_parameters(3, 4), truth=TruthSpec(kind="same-model"),
                 first_step=5, seed=2)  # fmt: skip


def test_a_same_model_truth_is_the_old_world_exactly(same: World) -> None:
    member = run_member(load_scenario("canyon"), same.params)
    assert same.truth_grid == same.grid and same.vx.shape[1:] == (50, 50)
    for name in ("vx", "vy", "depth"):
        assert np.array_equal(getattr(same, name)[1:], member[name])
        assert not getattr(same, name)[0].any()
    rng = np.random.default_rng(0)
    for tau, x, y in zip(rng.uniform(-50, 1200, 200), rng.uniform(-30, 2030, 200),
                         rng.uniform(-30, 1530, 200), strict=True):  # fmt: skip
        assert same.velocity(tau, x, y) == _old_velocity(same, tau, x, y)


def test_a_model_error_truth_differs_from_the_coarse_model(world: World, same: World) -> None:
    assert world.truth == TruthSpec() and world.truth_grid.shape == (100, 100)
    assert world.grid == same.grid and world.truth_grid.extent_m == world.grid.extent_m
    assert world.cell_of(1020.0, 765.0) == same.cell_of(1020.0, 765.0) == (25, 25)
    k = 15  # an output step; averaged back to the map grid, close but not the same
    back = world.depth[k].reshape(50, 2, 50, 2).mean(axis=(1, 3))
    rel = np.linalg.norm(back - same.depth[k]) / np.linalg.norm(same.depth[k])
    assert 0.01 < rel < 0.3, rel
    pts = [(600.0, 1020.0, 765.0), (700.0, 500.0, 700.0), (800.0, 1500.0, 800.0)]
    for tau, x, y in pts:
        v1, v2 = np.array(world.velocity(tau, x, y)), np.array(same.velocity(tau, x, y))
        assert np.hypot(*v2) > 0.05 and 0 < np.hypot(*(v1 - v2)) < np.hypot(*v2)
        assert world.depth_at(tau, x, y) != same.depth_at(tau, x, y)


def test_depth_is_sampled_like_the_velocity_on_the_truth_grid(world: World) -> None:
    s = 3
    tau = (s + 1) * world.step_s
    r, c = 51, 40
    x, y = (c + 0.5) * world.dx, (r + 0.5) * world.dy
    assert world.depth_at(tau, x, y) == pytest.approx(world.depth[world.first_step + s + 1, r, c])
    # halfway between two output times and two cell centres: the mean of the four values
    tau_mid = tau - 0.5 * world.step_s
    k = world.first_step + s + 1
    quad = world.depth[k - 1 : k + 1, r, c : c + 2]
    assert world.depth_at(tau_mid, x + 0.5 * world.dx, y) == pytest.approx(quad.mean(), abs=1e-12)


def test_a_drifter_on_dry_ground_is_stranded_and_never_moves(world: World) -> None:
    x, y = 1000.0, 40.0  # high on the north wall
    assert world.depth_at(1500.0, x, y) < world.draft_m
    world.drop("t-dry", "uav1", x, y, 100.0)
    assert world.position("t-dry", 1500.0) == (x, y)
    read = world.read("t-dry", 1500.0)
    assert read.stranded and read.velocity == pytest.approx((0.0, 0.0), abs=read.error_bound[0])


def test_a_drifter_in_deep_water_moves_and_is_not_stranded(world: World) -> None:
    k = world.first_step + 5
    r, c = np.unravel_index(np.argmax(world.depth[k]), world.depth[k].shape)
    x, y = (c + 0.5) * world.dx, (r + 0.5) * world.dy
    world.drop("t-wet", "uav1", x, y, 4 * world.step_s)
    read = world.read("t-wet", 4 * world.step_s + 30.0)
    assert not read.stranded and read.depth_m > 0.1
    assert np.hypot(*np.subtract(world.position("t-wet", 4 * world.step_s + 30.0), (x, y))) > 3


def test_a_grounded_drifter_refloats_when_the_water_rises() -> None:
    w = World("canyon", hidden_parameters(3, 4), first_step=0, seed=2)
    x, y = 600.0, 700.0
    times = [t for t in np.arange(0.0, 900.0, 10.0) if w.depth_at(t, x, y) >= w.draft_m]
    assert times and times[0] > 20.0  # dry before the rain, afloat later
    w.drop("t-late", "uav1", x, y, 0.0)  # flood time 0: no water yet
    early = times[0] - 20.0
    assert w.position("t-late", early) == (x, y) and w.read("t-late", early).stranded
    later = w.read("t-late", times[0] + 60.0)
    assert not later.stranded and w.position("t-late", times[0] + 60.0) != (x, y)
    # a window that ends afloat but starts grounded is stranded too
    assert w.read("t-late", times[0] + 1.0, 10.0).stranded


def test_depth_reads_have_the_sensor_error(world: World) -> None:
    t0 = 6 * world.step_s
    errors = []
    for n in range(400):
        name = f"t-depth-{n}"
        world.drop(name, "uav2", 900.0 + n, 760.0, t0)
        read = world.read(name, t0 + 10.0)
        truth = world.depth_at(t0 + 10.0, *world.position(name, t0 + 10.0))
        errors.append(read.depth_m - truth)
        assert read.depth_error_m == world.depth_error_m == 0.02
    assert world.read("t-depth-0", t0 + 10.0) == world.read("t-depth-0", t0 + 10.0)
    e = np.array(errors)
    assert abs(e.mean()) < 4 * 0.02 / np.sqrt(e.size)
    assert e.std() == pytest.approx(0.02, rel=0.15)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"draft_m": -0.01}, "draft_m"),
        ({"draft_m": float("nan")}, "draft_m"),
        ({"depth_error_m": -1.0}, "depth_error_m"),
        ({"depth_error_m": float("inf")}, "depth_error_m"),
        ({"truth": "model-error"}, "TruthSpec"),
    ],
)
def test_bad_drifter_settings_are_input_errors(change: dict[str, object], message: str) -> None:
    with pytest.raises(InputError, match=message):
        World("canyon", np.zeros(4), **change)  # type: ignore[arg-type]
