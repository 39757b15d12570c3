"""``swarm experiment sensing``: structure, the planner's advantage on a PCE truth, bad input."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.app.sensing_experiment import METHODS, SensingConfig, _advance, _lanes, run_experiment
from swarm.errors import InputError


@pytest.fixture(scope="module")
def pce_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    work = tmp_path_factory.mktemp("sensing")
    cfg = SensingConfig(seeds=4, steps=5, truth="pce", order=1, members=20, workers=1)
    return run_experiment(cfg, progress=False, workdir=work)


def test_structure_and_planner_beats_random_on_a_pce_truth(pce_run: dict) -> None:
    res = pce_run
    assert res["seeds"] == 4 and res["steps"] == 5
    assert set(res["methods"]) == set(METHODS)
    for m in METHODS:
        for key in ("criterion", "param_rmse", "interval_width", "a_opt"):
            assert len(res["methods"][m][key]) == 5
    # with the surrogate as the truth, planned A-optimal drops must beat random ones clearly:
    # the posterior variance they leave (what they minimise) and the real error
    fin = res["final"]
    assert fin["planned"]["a_opt"] < 0.5 * fin["random"]["a_opt"]
    assert fin["planned"]["param_rmse"] < 0.8 * fin["random"]["param_rmse"]
    # more measurements never raise the posterior trace of one run
    for rec in res["records"]:
        tr = [s["a_opt"] for s in rec["methods"]["planned"]["per_step"]]
        assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(tr))


def test_tracks_stay_in_reach_and_apart(pce_run: dict) -> None:
    pb = pce_run["_pb"]
    hx, hy = pb.spacing
    for rec in pce_run["records"]:
        for m in METHODS:
            track = np.array(rec["methods"][m]["track"])  # (steps, j, 2)
            prev = np.array(pb.starts)
            for cells in track:
                d = np.hypot((cells[:, 0] - prev[:, 0]) * hy, (cells[:, 1] - prev[:, 1]) * hx)
                assert (d <= pb.radius + 1e-9).all(), m
                assert len({tuple(c) for c in cells}) == len(cells), m
                prev = cells


def test_lawnmower_path_advances_by_arc_length() -> None:
    lanes = _lanes(np.ones((10, 20), dtype=bool), 2, 100.0, (40.0, 30.0))
    assert len(lanes) == 2 and lanes[0][0, 1] <= lanes[1][0, 1]
    path = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]])
    p, s = _advance(path, 0.0, 120.0)
    assert np.allclose(p, [100.0, 20.0]) and s == 120.0
    p, _ = _advance(path, 120.0, 60.0)  # 30 m past the end (150 m): walks back 30 m
    assert np.allclose(p, [100.0, 20.0])


def test_bad_config() -> None:
    with pytest.raises(InputError, match="truth"):
        SensingConfig(truth="nature").check()
    with pytest.raises(InputError, match="methods"):
        SensingConfig(methods=("planned", "psychic")).check()
    with pytest.raises(InputError, match="starts"):
        SensingConfig(agents=3, starts=((1, 1),)).check()


def test_cli_json_and_errors(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "swarm.cli"]
    ok = subprocess.run(
        [*cmd, "experiment", "sensing", "--seeds", "1", "--steps", "2", "--order", "1",
         "--members", "20", "--methods", "planned", "random", "--truth", "pce",
         "--out", str(tmp_path / "o"), "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    out = json.loads(ok.stdout)
    assert out["seeds"] == 1 and out["steps"] == 2
    assert set(out["methods"]) == {"planned", "random"}
    assert len(out["methods"]["planned"]["param_rmse"]) == 2
    for f in ("table.md", "results.json", "trajectories.png", "uncertainty.png"):
        assert (tmp_path / "o" / f).stat().st_size > 0
    bad = subprocess.run(
        [*cmd, "experiment", "sensing", "--steps", "30", "--database",
         str(tmp_path / "o" / "canyon-o1-m20-d3150.h5")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert bad.returncode == 2
    assert bad.stderr.startswith("swarm: error:") and len(bad.stderr.strip().splitlines()) == 1


def test_drifters_advect_and_leave_the_map(pce_run: dict) -> None:
    from swarm.app.sensing_experiment import _Run

    pb = pce_run["_pb"]
    ny, nx = pb.shape
    hx, _hy = pb.spacing
    run = _Run(pb, "random", 0, np.zeros((pb.sur.shape[0], ny, nx, 2)))
    xy = np.array([[100.0, 100.0], [nx * hx - 5.0, 200.0]])
    v = np.array([0.5, -0.25])  # m/s east, north
    moved, alive = run._move(xy, np.array([True, True]), lambda c: np.tile(v, (len(c), 1)))
    assert np.allclose(moved[0], xy[0] + v * pb.cfg.step_s)
    assert alive.tolist() == [True, False]  # the second one left through the east edge


def test_retracking_adds_measurements(tmp_path: Path) -> None:
    cfg = SensingConfig(
        seeds=1, steps=4, truth="pce", order=1, members=20, workers=1, retrack_m=120.0,
        methods=("planned", "random"),
    )  # fmt: skip
    res = run_experiment(cfg, progress=False, workdir=tmp_path)
    per = res["records"][0]["methods"]["planned"]["per_step"]
    assert per[-1]["measurements"] > 2 * 4  # drops plus re-measured drifters
    assert all(b["a_opt"] <= a["a_opt"] for a, b in itertools.pairwise(per))


def test_the_mission_configuration_reports_posteriors_and_bootstrap_ratios(tmp_path: Path) -> None:
    """The default truth is the world with model error: per-step posterior SDs, the 90 %
    intervals' coverage, strandings, the ratio intervals; JSON and files."""
    cmd = [sys.executable, "-m", "swarm.cli"]
    ok = subprocess.run(
        [*cmd, "experiment", "sensing", "--agents", "2", "--seeds", "2", "--steps", "2",
         "--order", "1", "--members", "20", "--calibration-seeds", "1", "--methods", "planned",
         "random", "--out", str(tmp_path / "o"), "--json", "--workers", "1"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr[-3000:]
    out = json.loads(ok.stdout)
    assert out["truth"] == "model-error" and out["measure"] == "velocity+depth"
    assert out["first_step"] == 15 and out["sensing_start_s"] == 1350.0
    for m in ("planned", "random"):
        sd = out["methods"][m]["posterior_sd"]
        assert len(sd) == 2 and len(sd[0]) == 4 and all(0 < v <= 1.0 for v in sd[-1])
        assert 0.0 <= out["methods"][m]["ci90_coverage"] <= 1.0
        assert len(out["methods"][m]["param_rmse"]) == 2
    r = out["ratios"]["planned/random"]
    assert r["ci90"][0] <= r["ratio"] <= r["ci90"][1]
    me = out["calibration"]["model_error"]
    assert me["velocity_floor_m_s"] > 0 and me["corr_length_m"] > 0
    for f in ("table.md", "results.json", "trajectories.png", "uncertainty.png"):
        assert (tmp_path / "o" / f).stat().st_size > 0
    assert "posterior SD" in (tmp_path / "o" / "table.md").read_text()
