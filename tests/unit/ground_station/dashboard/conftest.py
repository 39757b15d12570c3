from __future__ import annotations

from pathlib import Path

import pytest

from swarm.flood.scenario import load_scenario
from swarm.pce.build import build_database
from swarm.pce.database import CoefficientDatabase, read_database


@pytest.fixture(scope="package")
def db(tmp_path_factory: pytest.TempPathFactory) -> CoefficientDatabase:
    path: Path = tmp_path_factory.mktemp("dashdb") / "canyon.h5"
    build_database(load_scenario("canyon"), path, members=20, holdout=5, order=1, progress=False)
    return read_database(path)
