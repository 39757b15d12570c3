"""``swarm ground``'s settings: a bad basemap stops it at once with one line naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm.cli import main
from tests.unit.ground_station.dashboard.test_basemap import write_basemap


@pytest.mark.parametrize("make", ["missing", "not-a-basemap"])
def test_a_bad_basemap_is_one_error_line(
    make: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "basemap.pmtiles"
    if make == "not-a-basemap":
        path.write_text("hello")
    data = tmp_path / "data"
    code = main(["ground", "--data-dir", str(data), "--dashboard", "127.0.0.1:0",
                 "--basemap", str(path), "--listen", "tcp/127.0.0.1:0"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(f"swarm: error: --basemap {path}: ")
    assert ("No such file" if make == "missing" else "neither a PMTiles nor an MBTiles") in err[0]
    assert not list(data.glob("pce-*.h5"))  # it stopped before building a database


def test_a_good_basemap_is_taken(tmp_path: Path) -> None:
    import argparse

    from ground_station.process import add_arguments, dashboard_config

    write_basemap(tmp_path / "b.mbtiles", range(10, 11))
    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["--basemap", str(tmp_path / "b.mbtiles"), "--dashboard", "127.0.0.1:0"])
    assert dashboard_config(args, tmp_path).basemap == tmp_path / "b.mbtiles"
    assert dashboard_config(p.parse_args([]), tmp_path).basemap is None


def test_an_agent_database_of_another_model_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database

    canyon = load_scenario("canyon")
    build_database(canyon, tmp_path / "a.h5", members=6, holdout=0, order=1, progress=False)
    build_database(canyon, tmp_path / "b.h5", members=15, holdout=0, order=2, progress=False)
    common = ["ground", "--data-dir", str(tmp_path / "g"), "--dashboard", "off",
              "--listen", "tcp/127.0.0.1:0", "--estimator", "pce", "--duration", "1"]  # fmt: skip
    code = main([*common, "--database", str(tmp_path / "a.h5"),
                 "--agent-database", str(tmp_path / "b.h5")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith(
        f"swarm: error: agent database {tmp_path / 'b.h5'}: not the ground's database nor its"
        " reduced form (made from data sha256 "
    )
    code = main([*common, "--database", str(tmp_path / "a.h5"), "--reduced"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "with --database give --agent-database" in err[0]
    code = main([*common, "--database", str(tmp_path / "a.h5"), "--agent-database", "nope.h5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["swarm: error: --agent-database nope.h5: no such file"]
