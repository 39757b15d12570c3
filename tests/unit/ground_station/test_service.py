"""The ground service's ingest: where a measurement was decides how the model is read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ground_station.service import GroundConfig, GroundStation
from ground_station.store import SQLiteStore
from swarm.bus.estimates import EstimateReceiver
from swarm.bus.keys import estimate_key, measurement_key
from swarm.bus.memory import MemoryBus
from swarm.errors import InputError
from swarm.flood.scenario import load_scenario
from swarm.messages import FloodEstimate, Measurement
from swarm.pce.build import build_database

MISSION = "m1"


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("db") / "canyon.h5"
    build_database(load_scenario("canyon"), path, members=12, holdout=3, order=1, progress=False)
    return path


def _measurement(i: int, cell: tuple[int, int], x_m: float, y_m: float) -> Measurement:
    return Measurement(
        src="uav1", seq=i + 1, time=1000.0, mission=MISSION, measurement_id=f"uav1-m{i}",
        drop_id=f"uav1-d{i}", drifter_id=f"uav1-s{i}", agent="uav1", step=12, cell=cell,
        x_m=x_m, y_m=y_m, velocity=(0.1, -0.2), error_bound=(0.05, 0.05), measured_at=1000.0,
    )  # fmt: skip


def test_positions_are_used_and_a_drifter_off_the_map_is_stored_not_used(
    tmp_path: Path, database: Path
) -> None:
    bus = MemoryBus()
    store = SQLiteStore(tmp_path / "ground.sqlite", MISSION)
    ground = GroundStation(
        bus.transport("ground", mission=MISSION, role="ground"), store, database,
        GroundConfig(estimate_period_s=0.0, refine_on_model=False), clock=lambda: 1000.0,
    )  # fmt: skip
    ground.start()
    dx, dy = abs(ground.db.grid.dx_m), abs(ground.db.grid.dy_m)
    ny, nx = ground.db.grid.ny, ground.db.grid.nx
    uav = bus.transport("uav1", mission=MISSION)
    key = measurement_key(MISSION, "uav1")
    sent = [
        _measurement(0, (10, 20), 20.75 * dx, 10.25 * dy),  # in cell (10, 20), off its centre
        _measurement(1, (10, nx - 1), (nx + 0.4) * dx, 10.5 * dy),  # floated off the east edge
        _measurement(2, (5, 5), 0.0, 0.0),  # a position that disagrees with its cell
    ]
    for m in sent:
        uav.publish_reliable(key, m)
    assert sorted(r.message.measurement_id for r in store.measurements(MISSION)) == [
        m.measurement_id for m in sent
    ]
    assert ground.rejected == 1
    obs = ground.observations()
    assert obs.m == 2 and obs.pos is not None
    by_cell = {tuple(c): p for c, p in zip(obs.cells.tolist(), obs.pos, strict=True)}
    assert np.allclose(by_cell[(10, 20)], [9.75, 20.25])  # cell-centre coordinates
    assert np.allclose(by_cell[(5, 5)], [5.0, 5.0])
    assert ny > 10
    ground.close()


def test_the_posterior_estimate_carries_intervals_and_the_local_surrogate(
    tmp_path: Path, database: Path
) -> None:
    """With the scenario the ground estimates on the flood model: a 90 % interval per
    parameter, the local surrogate for the planners, and a stranded drifter's depth only."""
    bus = MemoryBus()
    store = SQLiteStore(tmp_path / "ground.sqlite", MISSION)
    cfg = GroundConfig(estimate_period_s=0.0, calibration_seeds=2, local_steps=4)
    ground = GroundStation(
        bus.transport("ground", mission=MISSION, role="ground"), store, database, cfg,
        scenario=load_scenario("canyon"), clock=lambda: 1000.0,
    )  # fmt: skip
    assert ground.posterior is not None
    ground.start()
    dx, dy = abs(ground.db.grid.dx_m), abs(ground.db.grid.dy_m)
    uav = bus.transport("uav1", mission=MISSION)
    key = measurement_key(MISSION, "uav1")
    wet = _measurement(0, (25, 20), 20.5 * dx, 25.5 * dy)
    uav.publish_reliable(key, Measurement(**{**wet.__dict__, "depth_m": 0.12,
                                            "depth_error_m": 0.02}))  # fmt: skip
    dry = _measurement(1, (2, 20), 20.5 * dx, 2.5 * dy)
    uav.publish_reliable(key, Measurement(**{**dry.__dict__, "depth_m": 0.01,
                                            "depth_error_m": 0.02, "stranded": True}))  # fmt: skip
    assert ground.tick()
    est = ground.estimate
    assert est is not None and est.n_measurements == 2
    assert est.local_jacobian is not None and est.local_error is not None
    assert est.local_jacobian.shape == (4, ground.db.grid.ny, ground.db.grid.nx, 3, 4)
    assert est.credible_lower is not None and est.credible_upper is not None
    assert (est.credible_lower < est.xi).all() and (est.xi < est.credible_upper).all()
    assert est.first_step == 12
    # 2 velocity components of the wet read, its depth, and the stranded one's depth only
    assert ground.posterior.posterior.n_obs == 4
    sd = np.sqrt(np.diag(est.cov))
    assert (sd < 1.0).all()  # the reads informed the prior


@pytest.mark.parametrize("sample_max", [1 << 30, 0])
def test_estimates_go_as_one_sample_or_in_chunks_by_size(
    tmp_path: Path, database: Path, sample_max: int
) -> None:
    """Under ``estimate_sample_max_bytes`` an estimate is one sample on ``ground/estimate``;
    over it, packed chunks announced on ``ground/estimate/announce``, which an agent's
    receiver fetches whole; either way the agent ends with the estimate."""
    bus = MemoryBus()
    uav = bus.transport("uav1", mission=MISSION)
    samples: list[FloodEstimate] = []
    fetched: list[FloodEstimate] = []
    uav.subscribe(estimate_key(MISSION), lambda k, m: samples.append(m))  # type: ignore[arg-type]
    receiver = EstimateReceiver(uav, lambda k, m: fetched.append(m), worker=lambda job: job())  # type: ignore[arg-type]
    receiver.subscribe()
    ground = GroundStation(
        bus.transport("ground", mission=MISSION, role="ground"),
        SQLiteStore(tmp_path / "ground.sqlite", MISSION), database,
        GroundConfig(estimate_period_s=0.0, estimator="pce", estimate_sample_max_bytes=sample_max,
                     estimate_chunk_bytes=8 << 10),
        clock=lambda: 1000.0,
    )  # fmt: skip
    ground.start()
    uav.publish_reliable(measurement_key(MISSION, "uav1"), _measurement(0, (10, 20), 30.0, 20.0))
    assert ground.tick()
    sent = ground.estimate
    assert sent is not None and sent.version == 2
    got = samples if sample_max else fetched
    assert [e.version for e in got] == [1, 2] and not (fetched if sample_max else samples)
    assert [s["as"] for s in ground.sent] == ["sample" if sample_max else "chunks"] * 2
    if sample_max:
        assert got[-1] == sent
    else:
        assert ground.sent[-1]["bytes"] < ground.sent[-1]["payload"] / 3
        assert ground.sent[-1]["chunks"] >= 2 and receiver.snapshot()["fetched"] == 2
        assert np.abs(got[-1].velocity - sent.velocity)[sent.depth >= 0.01].max() <= 5e-4 + 1e-6
        assert np.array_equal(got[-1].flooded, sent.flooded) and got[-1].time == sent.time
    ground.close()
    with pytest.raises(InputError, match="estimate_chunk_bytes"):
        GroundConfig(estimate_chunk_bytes=0).check()
