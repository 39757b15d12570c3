"""Scenario -> ensemble -> PCE -> database, and the ``swarm ground ensemble`` command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.flood import load_scenario
from swarm.pce import read_database
from swarm.pce.build import build_database, run_member

SMALL = """
name = "small"
duration_s = 540.0
output_dt_s = 90.0
[terrain]
kind = "canyon"
nx = 16
ny = 12
[[clouds]]
x_m = 1000.0
y_m = 750.0
spread_m = 300.0
rate_mm_h = 290.0
[manning]
default = 0.03
[boundary]
west = "outflow"
[priors]
rain_rate = { mean = 290.0, std_rel = 0.15, unit = "mm/h" }
manning = { mean = 0.03, std_rel = 0.15, unit = "s m^-1/3" }
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("sc") / "small.toml"
    p.write_text(SMALL)
    return p


def test_build_writes_a_database_that_reproduces_the_members(small: Path, tmp_path: Path) -> None:
    sc = load_scenario(small)
    rep = build_database(sc, tmp_path / "db.h5", members=12, holdout=4, order=2, progress=False)
    db = read_database(tmp_path / "db.h5")
    assert db.content_sha256 == rep.content_sha256
    assert db.members == 12 and db.order == 2 and (db.grid.ny, db.grid.nx) == (12, 16)
    assert np.allclose(db.times_s, np.arange(1, 7) * 90.0)
    assert [p.name for p in db.priors] == ["rain_rate", "manning"]
    # the expansion at the prior mean is close to the model run at the mean
    mean_run = run_member(sc, np.array([290.0, 0.03]))
    pred = db.pce("depth").evaluate(np.zeros(2))
    scale = np.abs(mean_run["depth"]).max()
    assert np.abs(pred - mean_run["depth"]).max() < 0.05 * scale
    # hold-out figures are there and sane
    for v in ("vx", "vy", "depth", "velocity"):
        assert 0.0 <= rep.holdout_rel_error[v] < 1.0
    assert len(rep.holdout_per_step["depth"]) == 6
    back = read_database(tmp_path / "db.h5")
    assert set(back.error_maps) == {"vx", "vy", "depth"}
    assert back.error_maps["vx"].shape == (6, *rep.grid) and (back.error_maps["vx"] >= 0).all()


def test_too_few_members_fail_before_running(small: Path, tmp_path: Path) -> None:
    sc = load_scenario(small)
    with pytest.raises(InputError, match="5 members cannot fit an order-2 PCE in 2 parameters"):
        build_database(sc, tmp_path / "x.h5", members=5, order=2, progress=False)
    assert not (tmp_path / "x.h5").exists()


def test_ground_ensemble_command_json(small: Path, tmp_path: Path) -> None:
    out = tmp_path / "db.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "ground", "ensemble", "--scenario", str(small),
         "--members", "6", "--holdout", "3", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    for key in ("members", "grid", "steps", "fit_s", "holdout_rel_error", "path"):
        assert key in res
    assert res["members"] == 6 and res["grid"] == [12, 16] and res["steps"] == 6
    assert Path(res["path"]) == out and out.is_file()
    bad = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "ground", "ensemble", "--scenario", "nowhere"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.startswith("swarm: error: unknown scenario")
    assert "Traceback" not in bad.stderr


def test_build_writes_the_reduced_database_and_scores_it(small: Path, tmp_path: Path) -> None:
    from swarm.pce.reduced import read_reduced

    sc = load_scenario(small)
    rep = build_database(
        sc, tmp_path / "db.h5", members=12, holdout=4, order=2, progress=False,
        reduced=tmp_path / "red.h5", draft_m=0.01, margin_cells=1,
    )  # fmt: skip
    red_rep = rep.reduced
    assert red_rep is not None and red_rep["margin_cells"] == 1 and red_rep["draft_m"] == 0.01
    red, db = read_reduced(tmp_path / "red.h5"), read_database(tmp_path / "db.h5")
    assert red.source_data_sha256 == db.data_sha256 == rep.data_sha256  # made from that file
    assert (
        red.kept_fraction == pytest.approx(red_rep["kept_fraction"]) and 0 < red.kept_fraction < 1
    )
    assert red_rep["bytes"] == (tmp_path / "red.h5").stat().st_size < red_rep["dense_bytes"]
    err = red_rep["holdout_water_error"]
    for v in ("vx", "vy", "depth"):
        assert 0 < err["dense"][v] < 1 and 0 < err["reduced"][v] < 1
    assert red_rep["worst_increase"] == pytest.approx(
        max(err["reduced"][v] - err["dense"][v] for v in err["dense"])
    )
    # the reduced coefficients are the dense ones on the water, within half a quantum
    water = red.dense("depth") != 0
    assert (
        np.abs(red.dense("vx") - np.where(water.any(axis=0), db.coef["vx"], 0)).max() <= 5e-4 + 1e-6
    )


def test_a_build_past_the_memory_limit_runs_from_disk(small: Path, tmp_path: Path) -> None:
    """Members past ``memory_limit_bytes`` go to a scratch file (float32): the same
    database to float32 rounding, the same scores, and the scratch file removed."""
    sc = load_scenario(small)
    kw = {"members": 12, "holdout": 4, "order": 2, "progress": False, "draft_m": 0.01}
    mem = build_database(sc, tmp_path / "mem.h5", reduced=tmp_path / "mem-r.h5", **kw)  # type: ignore[arg-type]
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    disk = build_database(
        sc, tmp_path / "disk.h5", reduced=tmp_path / "disk-r.h5", memory_limit_bytes=1,
        scratch_dir=scratch, **kw,  # type: ignore[arg-type]
    )  # fmt: skip
    assert disk.members_on_disk and not mem.members_on_disk
    assert list(scratch.iterdir()) == []
    a, b = read_database(tmp_path / "mem.h5"), read_database(tmp_path / "disk.h5")
    for v in ("vx", "vy", "depth"):
        scale = np.abs(a.coef[v]).max()
        assert np.abs(a.coef[v] - b.coef[v]).max() <= 1e-5 * scale
        assert disk.holdout_rel_error[v] == pytest.approx(mem.holdout_rel_error[v], rel=1e-4)
    assert mem.reduced is not None and disk.reduced is not None
    assert disk.reduced["kept_fraction"] == mem.reduced["kept_fraction"]
    for v, e in mem.reduced["holdout_water_error"]["reduced"].items():
        assert disk.reduced["holdout_water_error"]["reduced"][v] == pytest.approx(e, rel=1e-3)


def test_kept_members_refit_to_the_same_database(small: Path, tmp_path: Path) -> None:
    from swarm.pce.blockfit import fit_blocks
    from swarm.pce.members import MemberStore

    sc = load_scenario(small)
    build_database(
        sc, tmp_path / "db.h5", members=12, holdout=3, order=2, progress=False,
        keep_members=tmp_path / "members",
    )  # fmt: skip
    db = read_database(tmp_path / "db.h5")
    train = MemberStore.open(tmp_path / "members" / "train.h5")
    try:
        assert train.meta["params"].shape == (12, 2)
        fit = fit_blocks(
            train, train.meta["xi"], 2, db.priors, flood_threshold_m=sc.flood_threshold_m,
            draft_m=0.05,
        )  # fmt: skip
    finally:
        train.close()
    for v in ("vx", "vy", "depth"):
        np.testing.assert_array_equal(fit.coef[v], db.coef[v])
    assert MemberStore.open(tmp_path / "members" / "holdout.h5").n == 3


def test_ground_ensemble_refuses_bad_sizes(small: Path, tmp_path: Path) -> None:
    for flag, value in (("--memory-gb", "0"), ("--memory-gb", "inf"), ("--quantum-mm", "-1"),
                        ("--quantum-mm", "inf")):  # fmt: skip
        proc = subprocess.run(
            [sys.executable, "-m", "swarm.cli", "ground", "ensemble", "--scenario", str(small),
             "--members", "6", "--out", str(tmp_path / "db.h5"), "--reduced",
             str(tmp_path / "r.h5"), flag, value],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith(f"swarm: error: {flag} must be > 0 and finite")
        assert "Traceback" not in proc.stderr
