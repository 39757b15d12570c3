"""ReducedSurrogate: the dense surrogate's answers from a reduced database."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.flood.scenario import load_scenario
from swarm.pce.build import build_database
from swarm.pce.database import read_database
from swarm.pce.reduced import ReducedDatabase, drifter_water
from swarm.sensing.model import FieldSurrogate, VelocitySurrogate
from swarm.sensing.reduced import ReducedSurrogate


@pytest.fixture(scope="module")
def canyon(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("db") / "canyon.h5"
    build_database(load_scenario("canyon"), path, members=15, holdout=5, order=2, progress=False)
    return path


def _cells(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.stack([rng.integers(0, 50, n), rng.integers(0, 50, n)], axis=1)


def test_on_all_the_water_it_answers_as_the_dense_surrogate(canyon: Path) -> None:
    db = read_database(canyon)
    t = db.times_s.size
    everywhere = np.ones((t, db.grid.ny, db.grid.nx), dtype=bool)
    fine = dict.fromkeys(db.coef, 1e-7)  # a quantum far below float32's step at these values
    red = ReducedSurrogate(ReducedDatabase.from_dense(db, everywhere, draft_m=0.05, quanta=fine))
    dense = VelocitySurrogate(db)
    assert isinstance(red, FieldSurrogate) and red.shape == dense.shape and red.k == dense.k
    rng = np.random.default_rng(0)
    for step in (0, 17, t - 1):
        cells = _cells(rng, 40)
        xi = rng.normal(size=4)
        for a, b in zip(red.at(xi, step, cells), dense.at(xi, step, cells), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-5)
        for a, b in zip(
            red.depth_at(xi, step, cells), dense.depth_at(xi, step, cells), strict=True
        ):
            np.testing.assert_allclose(a, b, atol=1e-5)
        np.testing.assert_allclose(
            red.model_sigma(step, cells), dense.model_sigma(step, cells), rtol=1e-6
        )
        np.testing.assert_allclose(
            red.depth_model_sigma(step, cells), dense.depth_model_sigma(step, cells), rtol=1e-6
        )


def test_off_the_water_it_is_zero_and_on_it_within_the_quantum(canyon: Path) -> None:
    db = read_database(canyon)
    from swarm.pce.expansion import PCE

    depth = PCE(db.order, db.indices, db.coef["depth"].astype(np.float64)).evaluate(
        np.random.default_rng(1).normal(size=(8, 4))
    )
    water = drifter_water(depth, 0.05)
    red = ReducedSurrogate(ReducedDatabase.from_dense(db, water, draft_m=0.05))
    dense = VelocitySurrogate(db)
    step = 20
    wet = np.argwhere(water[step])
    dry = np.argwhere(~water[step])
    assert len(wet) and len(dry)
    xi = np.zeros(4)
    v, jac = red.at(xi, step, dry)
    assert (v == 0).all() and (jac == 0).all()
    v, jac = red.at(xi, step, wet)
    vd, jd = dense.at(xi, step, wet)
    terms = db.indices.shape[0]
    assert np.abs(v - vd).max() <= terms * 5e-4  # each coefficient within half a millimetre
    assert np.abs(jac - jd).max() <= terms * 2 * 5e-4


def test_bad_queries_are_named(canyon: Path) -> None:
    db = read_database(canyon)
    red = ReducedSurrogate(
        ReducedDatabase.from_dense(db, np.ones((db.times_s.size, 50, 50), dtype=bool), draft_m=0.05)
    )
    with pytest.raises(InputError, match="step 99"):
        red.at(np.zeros(4), 99, [[1, 1]])
    with pytest.raises(InputError, match="xi must be 4"):
        red.at(np.zeros(3), 0, [[1, 1]])
    with pytest.raises(InputError, match="step -1"):
        red.model_sigma(-1, [[1, 1]])
