"""Smooth drop trajectories: analytic limits, waypoints, hovers, bounds, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.errors import InfeasibleError, InputError
from swarm.sensing.trajectory import (
    Trajectory,
    check_drop_sequence,
    dynamic_reach_radius,
    min_flight_time,
    smooth_trajectory,
)

V, A, STEP, TAU = 10.0, 3.0, 90.0, 60.0
FLIGHT = STEP - TAU
R30 = V * (FLIGHT - V / A)  # bang-coast-bang reach in 30 s: 266.67 m


def _leg(d: float, angle: float = 0.0) -> np.ndarray:
    return np.array([[0.0, 0.0], [d * math.cos(angle), d * math.sin(angle)]])


def _random_mission(seed: int, legs: int, frac: float) -> tuple[np.ndarray, np.ndarray]:
    """Drops every STEP s, each leg a random direction and length up to frac * R30."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, legs)
    d = rng.uniform(0.2, frac, legs) * R30
    steps = np.column_stack([d * np.cos(ang), d * np.sin(ang)])
    wp = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)]) + np.array([4.0e3, -2.5e3])
    return wp, STEP * np.arange(legs + 1) + 100.0


def _dense(tr: Trajectory, per_interval: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.linspace(0.0, 1.0, per_interval, endpoint=False)
    ts = np.append((tr.t[:-1, None] + np.diff(tr.t)[:, None] * s).ravel(), tr.t[-1])
    return tr.sample(ts)


def _assert_bounds(tr: Trajectory, v_max: float = V, a_max: float = A) -> None:
    _, vel, acc = _dense(tr)
    speed, accel = np.hypot(*vel.T), np.hypot(*acc.T)
    assert speed.max() <= v_max * (1 + 1e-6)
    assert accel.max() <= a_max * (1 + 1e-6)
    assert tr.max_speed_m_s == pytest.approx(speed.max(), rel=1e-3)
    assert tr.max_acc_m_s2 == pytest.approx(accel.max(), rel=1e-9)


# ------------------------------------------------------------------ analytic


def test_reach_radius_is_bang_coast_bang() -> None:
    assert dynamic_reach_radius(V, A, FLIGHT) == pytest.approx(800.0 / 3.0)
    assert dynamic_reach_radius(V, A, FLIGHT) < V * FLIGHT  # the planner's 300 m is too far
    assert dynamic_reach_radius(V, A, 4.0) == pytest.approx(A * 16.0 / 4.0)  # never reaches V
    knee = 2 * V / A  # the two branches meet at V^2 / A
    assert dynamic_reach_radius(V, A, knee) == pytest.approx(V * V / A)
    assert dynamic_reach_radius(V, A, knee * (1 + 1e-9)) == pytest.approx(V * V / A)
    assert dynamic_reach_radius(V, A, 0.0) == 0.0


@pytest.mark.parametrize("t", [0.5, 3.0, 2 * V / A, 10.0, 30.0, 200.0])
def test_min_flight_time_inverts_reach(t: float) -> None:
    assert min_flight_time(V, A, dynamic_reach_radius(V, A, t)) == pytest.approx(t, rel=1e-12)


@pytest.mark.parametrize("dt", [0.5, 0.25])
def test_straight_leg_matches_bang_coast_bang_limit(dt: float) -> None:
    # Continuous acceleration costs the QP about v_max * dt of reach; above the
    # analytic limit nothing can fly it. Along +x the polygon has a vertex.
    tr = smooth_trajectory(_leg(R30 - 1.5 * V * dt), [0.0, STEP], hold_s=TAU, dt=dt)
    assert tr.max_speed_m_s == pytest.approx(V, rel=1e-4)  # it needs the full speed
    assert tr.max_acc_m_s2 == pytest.approx(A, rel=1e-4)  # and the full acceleration
    _assert_bounds(tr)
    with pytest.raises(InfeasibleError, match=r"leg 0 \(waypoint 0 -> 1\).*266\.7 m"):
        smooth_trajectory(_leg(R30 + 0.5), [0.0, STEP], hold_s=TAU, dt=dt)


def test_paper_leg_of_300_m_in_30_s_cannot_be_flown() -> None:
    with pytest.raises(InfeasibleError, match="leg 0"):
        smooth_trajectory(_leg(V * FLIGHT, 0.7), [0.0, STEP], hold_s=TAU)
    (leg,) = check_drop_sequence(_leg(V * FLIGHT, 0.7), [0.0, STEP], hold_s=TAU, v_max=V, a_max=A)
    assert not leg.feasible
    assert leg.margin_m == pytest.approx(R30 - 300.0)
    assert leg.min_flight_s == pytest.approx(300.0 / V + V / A)
    assert leg.margin_s == pytest.approx(FLIGHT - leg.min_flight_s)


def test_unconstrained_leg_is_the_minimum_jerk_quintic() -> None:
    # Far from the bounds the continuous optimum is d (10 s^3 - 15 s^4 + 6 s^5).
    d = 100.0
    tr = smooth_trajectory(_leg(d, 0.3), [0.0, STEP], hold_s=TAU, dt=0.25)
    ts = np.linspace(TAU, STEP, 61)
    pos, _, _ = tr.sample(ts)
    s = (ts - TAU) / FLIGHT
    along = pos @ np.array([math.cos(0.3), math.sin(0.3)])
    across = pos @ np.array([-math.sin(0.3), math.cos(0.3)])
    np.testing.assert_allclose(along, d * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=0.005 * d)
    np.testing.assert_allclose(across, 0.0, atol=1e-6)
    assert tr.max_speed_m_s == pytest.approx(1.875 * d / FLIGHT, rel=0.01)


# ------------------------------------------------------------ waypoints, hovers


def test_passes_each_waypoint_on_time_and_hovers() -> None:
    wp = np.array([[0.0, 0.0], [150.0, 80.0], [60.0, 250.0], [-100.0, 200.0]])
    ta = np.array([10.0, 100.0, 190.0, 280.0])
    tr = smooth_trajectory(wp, ta, hold_s=TAU)
    assert tr.t[0] == 10.0 and tr.t[-1] == 280.0 + TAU
    assert np.all(np.diff(tr.t) > 0) and np.diff(tr.t)[np.diff(tr.t) < TAU].max() <= 0.5 + 1e-12
    for w, t0 in zip(wp, ta, strict=True):
        hover = np.linspace(t0, t0 + TAU, 25)
        pos, vel, acc = tr.sample(hover)
        np.testing.assert_allclose(pos, np.broadcast_to(w, pos.shape), atol=1e-9)
        np.testing.assert_allclose(vel, 0.0, atol=1e-12)
        np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    # Between hovers it does move, and it is continuous (left limits = knots).
    pos, vel, acc = tr.sample(tr.t[1:] - 1e-7)
    np.testing.assert_allclose(pos, tr.pos[1:], atol=1e-4)
    np.testing.assert_allclose(vel, tr.vel[1:], atol=1e-4)
    np.testing.assert_allclose(acc, tr.acc[1:], atol=1e-4)
    assert tr.max_speed_m_s > 5.0
    _assert_bounds(tr)


def test_fly_through_and_moving_start() -> None:
    wp = np.array([[0.0, 0.0], [120.0, 0.0], [200.0, 100.0], [170.0, 150.0]])
    ta = np.array([0.0, 20.0, 45.0, 75.0])
    v0 = np.array([6.0, 1.0])
    tr = smooth_trajectory(wp, ta, hold_s=[0.0, 0.0, 20.0, 0.0], start_velocity=v0)
    np.testing.assert_allclose(tr.vel[0], v0)
    pos, vel, _ = tr.sample(ta)
    np.testing.assert_allclose(pos, wp, atol=1e-9)
    assert np.hypot(*vel[1]) > 1.0  # flies through waypoint 1
    np.testing.assert_allclose(vel[2], 0.0, atol=1e-12)  # hovers over waypoint 2
    assert tr.t[-1] == 75.0
    _assert_bounds(tr)


@pytest.mark.parametrize("v_max, a_max", [(10.0, 3.0), (6.0, 1.5)])
def test_bounds_hold_at_every_sample_on_hard_legs(v_max: float, a_max: float) -> None:
    # Legs near the QP's limit in several directions, between the polygon's vertices too.
    reach = dynamic_reach_radius(v_max, a_max, FLIGHT) - 2 * v_max * 0.5
    angles = [0.0, np.pi / 16, 0.9, 2.5, -2.0]
    steps = [0.975 * reach * np.array([math.cos(a), math.sin(a)]) for a in angles]
    wp = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    tr = smooth_trajectory(wp, STEP * np.arange(len(wp)), v_max=v_max, a_max=a_max)
    _assert_bounds(tr, v_max, a_max)
    assert tr.max_speed_m_s > 0.97 * v_max  # the bounds are active
    assert tr.max_acc_m_s2 > 0.97 * a_max


def test_random_ten_leg_mission_within_dynamic_reach() -> None:
    wp, ta = _random_mission(3, legs=10, frac=0.9)
    assert all(leg.feasible for leg in check_drop_sequence(wp, ta, hold_s=TAU))
    tr = smooth_trajectory(wp, ta, hold_s=TAU)
    pos, vel, _ = tr.sample(ta)
    np.testing.assert_allclose(pos, wp, atol=1e-9)
    np.testing.assert_allclose(vel, 0.0, atol=1e-12)
    _assert_bounds(tr)
    assert 0 < tr.solve_s < 5.0 and tr.iterations > 0


def test_the_infeasible_leg_is_named() -> None:
    wp, ta = _random_mission(4, legs=8, frac=0.8)
    step = wp[6] - wp[5]
    wp[6:] += step * (280.0 / np.hypot(*step) - 1.0)  # leg 5 becomes 280 m in 30 s
    checks = check_drop_sequence(wp, ta, hold_s=TAU)
    assert [c.leg for c in checks if not c.feasible] == [5]
    assert checks[5].distance_m == pytest.approx(280.0)
    assert checks[5].margin_m == pytest.approx(R30 - 280.0)
    with pytest.raises(
        InfeasibleError, match=r"^leg 5 \(waypoint 5 -> 6\) cannot be flown: 280\.0 m"
    ):
        smooth_trajectory(wp, ta, hold_s=TAU)


def test_infeasible_fly_through_chain_names_its_leg() -> None:
    # No hovers: the legs couple through the velocity; leg 2 asks for 14 m/s.
    wp = np.array([[0.0, 0.0], [90.0, 0.0], [180.0, 0.0], [320.0, 0.0]])
    with pytest.raises(InfeasibleError, match=r"^leg 2 \(waypoint 2 -> 3\)"):
        smooth_trajectory(wp, [0.0, 10.0, 20.0, 30.0], hold_s=0.0, start_velocity=(9.0, 0.0))


def test_each_weight_minimises_its_own_objective() -> None:
    wp, ta = _random_mission(5, legs=3, frac=0.6)

    def costs(tr: Trajectory) -> tuple[float, float]:
        h = np.diff(tr.t)
        jerk = float(np.sum(h[:, None] * tr.jerk**2))
        snap = float(np.sum(np.diff(tr.jerk, axis=0) ** 2 / ((h[1:] + h[:-1]) / 2)[:, None]))
        return jerk, snap

    j_only = costs(smooth_trajectory(wp, ta))
    s_only = costs(smooth_trajectory(wp, ta, jerk_weight=0.0, snap_weight=1.0))
    assert j_only[0] < s_only[0] * (1 - 1e-3)
    assert s_only[1] < j_only[1] * (1 - 1e-3)


def test_warm_start_gives_the_same_trajectory() -> None:
    wp, ta = _random_mission(6, legs=3, frac=0.7)
    cold = smooth_trajectory(wp, ta)
    warm = smooth_trajectory(wp, ta, warm_start=cold)
    np.testing.assert_array_equal(warm.t, cold.t)
    np.testing.assert_allclose(warm.pos, cold.pos, atol=1e-2)
    assert warm.iterations <= cold.iterations


# ----------------------------------------------------------------- bad inputs

WP = _leg(100.0)
TA = [0.0, STEP]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(waypoints=[[0.0, 0.0]], arrive_s=[0.0]), "shape"),
        (dict(waypoints=np.zeros((2, 3))), "shape"),
        (dict(arrive_s=[0.0, 1.0, 2.0]), "arrive_s must have shape"),
        (dict(waypoints=[[0.0, np.nan], [1.0, 1.0]]), "waypoints must be finite"),
        (dict(arrive_s=[0.0, np.inf]), "arrive_s must be finite"),
        (dict(arrive_s=[STEP, 0.0]), "strictly increasing"),
        (dict(arrive_s=[0.0, 0.0]), "strictly increasing"),
        (dict(hold_s=STEP), "no flight time"),
        (dict(hold_s=-1.0), "hold_s must be >= 0"),
        (dict(hold_s=[60.0, 60.0, 60.0]), "hold_s must be a scalar"),
        (dict(v_max=0.0), "v_max"),
        (dict(a_max=-3.0), "a_max"),
        (dict(a_max=np.nan), "a_max"),
        (dict(dt=0.0), "dt"),
        (dict(sides=3), "sides"),
        (dict(jerk_weight=0.0), "cannot both be 0"),
        (dict(snap_weight=-1.0), "snap_weight"),
        (dict(start_velocity=(1.0, 0.0)), "start at rest"),
        (dict(start_velocity=(11.0, 0.0), hold_s=[0.0, 60.0]), "exceeds the bounds"),
        (dict(start_velocity=(1.0, 2.0, 3.0), hold_s=0.0), "start_velocity"),
    ],
)
def test_bad_inputs_raise(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = dict(waypoints=WP, arrive_s=TA)
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        smooth_trajectory(**args)  # type: ignore[arg-type]


def test_bad_inputs_raise_in_the_checks() -> None:
    with pytest.raises(InputError, match="hovers at every drop"):
        check_drop_sequence(WP, TA, hold_s=0.0)
    with pytest.raises(InputError, match="strictly increasing"):
        check_drop_sequence(WP, [STEP, 0.0])
    with pytest.raises(InputError, match="flight_s"):
        dynamic_reach_radius(V, A, -1.0)
    with pytest.raises(InputError, match="v_max"):
        dynamic_reach_radius(0.0, A, 10.0)
    with pytest.raises(InputError, match="distance_m"):
        min_flight_time(V, A, np.nan)
    tr = smooth_trajectory(WP, TA)
    with pytest.raises(InputError, match="times must lie"):
        tr.sample([-1.0])
