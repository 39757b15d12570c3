"""The simulated world: flow interpolation, drifter advection, reads and their error bound."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.world.model import World, WorldError, hidden_parameters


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
    x, y = 25.5 * world.dx, 20.5 * world.dy
    world.drop("t-s2", "uav1", x, y, 400.0)
    coarse = world.position("t-s2", 460.0)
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
