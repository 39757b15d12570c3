"""swarm.pce.reduced: the drifter-water, quantised form of a coefficient database."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import h5py
import numpy as np
import pytest

from swarm.errors import InputError
from swarm.pce import database as dbmod
from swarm.pce.coefficients import CoefficientDatabase, GridInfo
from swarm.pce.errors import DatabaseError
from swarm.pce.expansion import HoldoutError, multi_indices
from swarm.pce.reduced import ReducedDatabase, read_reduced, write_reduced
from swarm.pce.sampling import Prior

T, NY, NX = 4, 6, 7
GRID = GridInfo(ny=NY, nx=NX, dx_m=30.0, dy_m=-30.0, crs="EPSG:32611", origin=(376000.0, 3.8e6))
PRIORS = (Prior("rain_rate", 100.0, 15.0, "mm/h"), Prior("manning", 0.05, 0.0075, "s m^-1/3"))


def _dense(seed: int = 0) -> CoefficientDatabase:
    rng = np.random.default_rng(seed)
    p1 = multi_indices(2, 2).shape[0]
    coef = {v: rng.normal(scale=0.5, size=(p1, T, NY, NX)) for v in ("vx", "vy", "depth")}
    return CoefficientDatabase(
        grid=GRID, times_s=np.arange(T) * 90.0, priors=PRIORS, order=2,
        indices=multi_indices(2, 2), coef=coef, members=12,
        holdout={"vx": HoldoutError(0.05, np.full(T, 0.05))},
        error_maps={"vx": np.abs(rng.normal(size=(T, NY, NX)))},
        created="2026-12-22T12:00:00+00:00",
    )  # fmt: skip


def _water(seed: int = 1) -> np.ndarray:
    w = np.random.default_rng(seed).random((T, NY, NX)) < 0.3
    w[0] = False  # a step without drifter water at all
    return w


def test_keeps_the_water_quantised_and_nothing_else() -> None:
    db, w = _dense(), _water()
    red = ReducedDatabase.from_dense(db, w, draft_m=0.05)
    assert red.kept_fraction == pytest.approx(w.mean())
    for var in ("vx", "vy", "depth"):
        dense = red.dense(var)
        want = np.where(w[None], db.coef[var], 0.0)
        assert np.abs(dense - want).max() <= 0.5e-3 + 1e-6  # within half a quantum
        assert (dense[:, ~w] == 0).all()
    assert red.water(0).size == 0
    np.testing.assert_array_equal(red.water(2), np.flatnonzero(w[2]))


def test_coef_at_is_the_dense_form_at_those_cells() -> None:
    db, w = _dense(), _water()
    red = ReducedDatabase.from_dense(
        db, w, draft_m=0.05, quanta={"vx": 2e-3, "vy": 1e-3, "depth": 5e-3}
    )
    cells = np.array([0, 5, 17, 41, NY * NX - 1, 17])  # repeats and dry cells too
    for step in range(T):
        for var in ("vx", "vy", "depth"):
            got = red.coef_at(var, step, cells)
            np.testing.assert_allclose(
                got, red.dense(var).reshape(-1, T, NY * NX)[:, step, cells], atol=1e-6
            )
    with pytest.raises(InputError, match="step 9"):
        red.coef_at("vx", 9, cells)
    with pytest.raises(InputError, match="no variable"):
        red.coef_at("eta", 0, cells)


def test_large_coefficients_are_stored_as_int32() -> None:
    db = _dense()
    coef = dict(db.coef)
    coef["depth"] = coef["depth"] * 100.0  # up to ~200 m: past int16 at 1 mm
    red = ReducedDatabase.from_dense(dataclasses.replace(db, coef=coef), _water(), draft_m=0.05)
    assert red.q["depth"].dtype == np.int32 and red.q["vx"].dtype == np.int16
    assert (
        np.abs(red.dense("depth") - np.where(_water()[None], coef["depth"], 0)).max() <= 5e-4 + 1e-4
    )


def test_round_trip_hashes_and_tampering(tmp_path: Path) -> None:
    red = ReducedDatabase.from_dense(_dense(), _water(), draft_m=0.05)
    digest = write_reduced(tmp_path / "r.h5", red)
    back = read_reduced(tmp_path / "r.h5")
    assert back.content_sha256 == digest and len(back.data_sha256) == 64
    for var in red.q:
        np.testing.assert_array_equal(back.q[var], red.q[var])
        np.testing.assert_array_equal(back.dense(var), red.dense(var))
    np.testing.assert_array_equal(back.error_maps["vx"], red.error_maps["vx"])
    assert back.holdout["vx"].overall == 0.05 and back.draft_m == 0.05
    assert back.priors == PRIORS and back.grid == GRID
    assert back.source_data_sha256 == ""  # made from a database in memory, not a file
    # the same numbers written again at another time: another content hash, the same data hash
    write_reduced(tmp_path / "r2.h5", dataclasses.replace(red, created="2027-01-01T00:00:00+00:00"))
    again = read_reduced(tmp_path / "r2.h5")
    assert again.data_sha256 == back.data_sha256 and again.content_sha256 != digest
    with h5py.File(tmp_path / "r.h5", "r+") as f:
        f["pce/vx/q"][0, 0] += 1
    with pytest.raises(DatabaseError, match="content hash mismatch"):
        read_reduced(tmp_path / "r.h5")
    # a dense database is not a reduced one, and the other way round
    dbmod.write_database(tmp_path / "d.h5", _dense())
    with pytest.raises(DatabaseError, match="floodswarm-pce-reduced"):
        read_reduced(tmp_path / "d.h5")
    with pytest.raises(DatabaseError, match="expected 'floodswarm-pce-coefficients'"):
        dbmod.read_database(tmp_path / "r2.h5")


def test_smaller_than_the_dense_file(tmp_path: Path) -> None:
    # a smooth flood in a tenth of a 120 x 140 grid: what compresses in a real one
    ny, nx = 120, 140
    y, x = np.mgrid[0:ny, 0:nx]
    p1 = multi_indices(2, 2).shape[0]
    rng = np.random.default_rng(3)
    amp = rng.normal(size=(p1, T, 1, 1))
    coef = {v: amp * np.sin(x / 9.0 + y / 13.0)[None, None] for v in ("vx", "vy", "depth")}
    db = CoefficientDatabase(
        grid=dataclasses.replace(GRID, ny=ny, nx=nx), times_s=np.arange(T) * 90.0,
        priors=PRIORS, order=2, indices=multi_indices(2, 2), coef=coef, members=12,
    )  # fmt: skip
    w = np.zeros((T, ny, nx), dtype=bool)
    w[:, 40:80, 30:72] = True  # 10 % of the cells
    dbmod.write_database(tmp_path / "d.h5", db)
    write_reduced(tmp_path / "r.h5", ReducedDatabase.from_dense(db, w, draft_m=0.05))
    dense, reduced = ((tmp_path / n).stat().st_size for n in ("d.h5", "r.h5"))
    assert reduced < dense / 5, (reduced, dense)  # 103,669 against 738,193 bytes (2026-12-22)


def test_bad_inputs_are_named() -> None:
    db = _dense()
    with pytest.raises(InputError, match="water: expected bool of shape"):
        ReducedDatabase.from_dense(db, np.ones((T, NY, NX)), draft_m=0.05)
    with pytest.raises(InputError, match="water: expected bool of shape"):
        ReducedDatabase.from_dense(db, np.ones((T, NY, NX + 1), dtype=bool), draft_m=0.05)
    with pytest.raises(InputError, match=r"quanta\['vy'\] must be > 0"):
        ReducedDatabase.from_dense(db, _water(), draft_m=0.05, quanta={"vx": 1e-3, "depth": 1e-3})
    coef = dict(db.coef)
    coef["vx"] = coef["vx"] * 1e7  # past int32 at 1 mm/s
    with pytest.raises(InputError, match="vx: a coefficient is not finite or over 2147483647"):
        ReducedDatabase.from_dense(dataclasses.replace(db, coef=coef), _water(), draft_m=0.05)
    with pytest.raises(InputError, match="draft_m must be > 0"):
        ReducedDatabase.from_dense(db, _water(), draft_m=0.0)
    red = ReducedDatabase.from_dense(db, _water(), draft_m=0.05)
    with pytest.raises(InputError, match="not strictly ascending"):
        dataclasses.replace(red, cells=red.cells[::-1].copy())
    with pytest.raises(InputError, match="offsets"):
        dataclasses.replace(red, offsets=red.offsets[::-1].copy())


def test_drifter_water_and_its_margin() -> None:
    from swarm.pce.reduced import drifter_water

    depth = np.zeros((3, 2, 7, 7))
    depth[1, 0, 3, 3] = 0.2  # one member, one cell, step 0
    depth[2, 1, 0, 0] = 0.04  # under the draft
    w0 = drifter_water(depth, 0.05, margin_cells=0)
    assert w0.sum() == 1 and w0[0, 3, 3]
    w1 = drifter_water(depth, 0.05, margin_cells=1)
    assert w1[0].sum() == 9 and w1[0, 2:5, 2:5].all() and not w1[1].any()
    assert drifter_water(depth, 0.05, margin_cells=2)[0].sum() == 25
    with pytest.raises(InputError, match="margin_cells"):
        drifter_water(depth, 0.05, margin_cells=-1)


def test_score_of_a_lossless_reduction_is_the_dense_score() -> None:
    from swarm.pce.reduced import score_reduction

    db = _dense()
    rng = np.random.default_rng(5)
    xi = rng.normal(size=(5, 2))
    test = {v: db.pce(v).evaluate(xi) + rng.normal(scale=0.1, size=(5, T, NY, NX)) for v in db.coef}
    test["depth"] = np.abs(test["depth"])
    everywhere = np.ones((T, NY, NX), dtype=bool)
    red = ReducedDatabase.from_dense(
        db, everywhere, draft_m=0.05, quanta=dict.fromkeys(db.coef, 1e-9)
    )
    s = score_reduction(db, red, xi, test)
    for v in db.coef:
        assert s.reduced[v] == pytest.approx(s.dense[v], rel=1e-6) and s.dense[v] > 0
    assert abs(s.worst_increase()) < 1e-6
    # a reduction to no water at all: the error of predicting zero, 1
    none = ReducedDatabase.from_dense(db, ~everywhere, draft_m=0.05)
    assert all(
        x == pytest.approx(1.0) for x in score_reduction(db, none, xi, test).reduced.values()
    )
