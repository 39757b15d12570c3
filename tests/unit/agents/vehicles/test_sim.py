"""The simulated point-mass vehicle: limits, arrival, battery."""

from __future__ import annotations

import math

import pytest

from agents.vehicles import VehicleError
from agents.vehicles.sim import SimVehicle


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_flies_the_route_within_its_speed_and_acceleration_limits() -> None:
    clock = Clock()
    v = SimVehicle(0.0, 0.0, clock=clock, speed_m_s=12.0, accel_m_s2=4.0, dt_s=0.1)
    v.start()
    v.fly_route([(100.0, 0.0), (200.0, 100.0), (300.0, 100.0)], 50.0)
    prev = (0.0, 0.0)
    while not v.status().arrived and clock.t < 100:
        clock.t += 0.1
        st = v.status()
        assert math.hypot(st.vx_mps, st.vy_mps) <= 12.0 + 1e-9
        dv = math.hypot(st.vx_mps - prev[0], st.vy_mps - prev[1])
        assert dv <= 4.0 * 0.1 + 1e-9
        prev = (st.vx_mps, st.vy_mps)
    st = v.status()
    assert st.arrived and st.waypoint == 3 and math.hypot(st.x_m - 300.0, st.y_m - 100.0) <= 1.5
    # the straight-line distance is 341 m: at most 12 m/s, and the start and stop take time
    assert 341.4 / 12.0 < clock.t < 341.4 / 12.0 + 8.0
    assert 341.0 < v.distance_m < 350.0
    assert 0.98 < st.battery < 1.0


def test_battery_runs_out_and_bad_routes_are_refused() -> None:
    clock = Clock()
    v = SimVehicle(0.0, 0.0, clock=clock, endurance_s=10.0)
    v.fly_route([(1e5, 0.0)], 50.0)
    clock.t = 30.0
    assert v.status().battery == 0.0
    with pytest.raises(VehicleError, match="battery"):
        v.fly_route([(0.0, 0.0)], 50.0)
    with pytest.raises(VehicleError, match="finite"):
        SimVehicle(0.0, 0.0, clock=clock).fly_route([(math.nan, 0.0)], 50.0)
    with pytest.raises(VehicleError, match="speed_m_s"):
        SimVehicle(0.0, 0.0, clock=clock, speed_m_s=0.0)
