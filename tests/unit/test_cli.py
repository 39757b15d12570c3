"""Tests of the ``swarm plan coverage`` command, run as a real process.

A successful run prints one JSON object and writes the artifacts; every bad
input ends with exit code 2, one ``swarm: error:`` line on stderr naming the
problem, no traceback, and no output folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine

from swarm.geodesic.maps import load_flood_map, write_two_mask_geotiff
from swarm.routing.missions import read_fence_wpl, read_qgc_plan, read_rally_wpl, read_wpl

N = 30
CELL_M = 30.0
TRANSFORM = (CELL_M, 0.0, 500000.0, 0.0, -CELL_M, 4000000.0)  # UTM 11N, near lon -117
ARTIFACTS = (
    "route.geojson",
    "route.plan",
    "route.waypoints",
    "fence.waypoints",
    "rally.waypoints",
    "routes.png",
    "metrics.json",
)


def _swarm(*args: str | Path, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def flood_masks() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flooded, water, nodata) of the small N x N test maps: two flooded patches, a river."""
    f = np.zeros((N, N), bool)
    f[5:8, 3:27] = True
    f[20:25, 10:15] = True
    w = np.zeros((N, N), bool)
    w[:, 18] = True
    w &= ~f
    nodata = np.zeros((N, N), bool)
    nodata[0, 0] = True
    return f, w, nodata


@pytest.fixture(scope="module")
def maps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("cli_maps")
    f, w, nodata = flood_masks()
    out = {
        "good": write_two_mask_geotiff(
            d / "good.tif", f, w, crs="EPSG:32611", transform=TRANSFORM, nodata=nodata
        ),
        "dry": write_two_mask_geotiff(
            d / "dry.tif", np.zeros((N, N), bool), w, crs="EPSG:32611", transform=TRANSFORM
        ),
    }
    bands = d / "three_bands.tif"
    with rasterio.open(
        bands,
        "w",
        driver="GTiff",
        height=N,
        width=N,
        count=3,
        dtype="uint8",
        crs="EPSG:32611",
        transform=Affine(*TRANSFORM),
    ) as ds:
        ds.write(np.zeros((3, N, N), np.uint8))
    out["bands"] = bands
    text = d / "notes.tif"
    text.write_text("this is not a GeoTIFF\n")
    out["text"] = text
    out["missing"] = d / "missing.tif"
    return out


@pytest.fixture(scope="module")
def good_run(
    maps: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> tuple[dict[str, object], Path]:
    out = tmp_path_factory.mktemp("cli_out") / "x"
    proc = _swarm("plan", "coverage", "--map", maps["good"], "--k", "3", "--json", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1  # --json: one object, no table
    return json.loads(lines[0]), out


def test_cli_module_has_main_guard() -> None:
    import swarm.cli

    assert 'if __name__ == "__main__":' in Path(swarm.cli.__file__).read_text()


def test_json_summary_has_required_keys(good_run: tuple[dict[str, object], Path]) -> None:
    result, _ = good_run
    assert result["k"] == 3
    for method in ("continuous", "discrete"):
        summary = result[method]
        assert isinstance(summary, dict)
        assert 0.0 < summary["coverage_pct"] <= 100.0
        assert summary["distance_cells"] > 0.0
        assert summary["distance_m"] == pytest.approx(summary["distance_cells"] * CELL_M, abs=0.1)
    tour = result["tour"]
    assert isinstance(tour, list)
    assert tour[0] == 0 and sorted(tour) == [0, 1, 2, 3]
    assert isinstance(result["optimal"], bool)
    assert result["n_flooded"] == int(load_flood_map(Path(str(result["map"]))).n_flooded)


def test_artifacts_exist_and_parse(
    good_run: tuple[dict[str, object], Path], maps: dict[str, Path]
) -> None:
    result, out = good_run
    for name in ARTIFACTS:
        assert (out / name).is_file(), name
    assert sorted(result["files"]) == sorted(ARTIFACTS)  # type: ignore[arg-type]
    # no temporary folder is left next to the output
    assert [p.name for p in out.parent.iterdir()] == ["x"]

    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("k", "continuous", "discrete", "tour", "optimal"):
        assert metrics[key] == result[key]

    gj = json.loads((out / "route.geojson").read_text())
    assert gj["type"] == "FeatureCollection"
    routes = [f for f in gj["features"] if f["geometry"]["type"] == "LineString"]
    assert {f["properties"]["name"] for f in routes} == {"continuous", "discrete"}
    points = [f for f in gj["features"] if f["geometry"]["type"] == "Point"]
    assert len(points) == 3

    start = result["start"]
    assert isinstance(start, dict)
    fmap = load_flood_map(maps["good"])
    lon_edges, lat_edges = fmap.to_lonlat(
        [-0.5, N - 0.5, -0.5, N - 0.5], [-0.5, -0.5, N - 0.5, N - 0.5]
    )
    for mission in (read_qgc_plan(out / "route.plan"), read_wpl(out / "route.waypoints")):
        assert mission.home == pytest.approx((start["lon"], start["lat"], 0.0), abs=1e-7)
        assert len(mission.lon) >= 3
        np.testing.assert_allclose(mission.alt_m, 60.0)
        assert (mission.takeoff_alt_m, mission.frame) == (60.0, 3)  # take-off, relative frame
        assert mission.return_to_launch
        assert (mission.lon >= lon_edges.min()).all() and (mission.lon <= lon_edges.max()).all()
        assert (mission.lat >= lat_edges.min()).all() and (mission.lat <= lat_edges.max()).all()
    plan = read_qgc_plan(out / "route.plan")
    wpl = read_wpl(out / "route.waypoints")
    np.testing.assert_allclose(plan.lon, wpl.lon, atol=1e-7)
    np.testing.assert_allclose(plan.lat, wpl.lat, atol=1e-7)
    # the fence is the map's extent (a projected map: densified edges), the rally point home
    fence, rally = read_fence_wpl(out / "fence.waypoints"), read_rally_wpl(out / "rally.waypoints")
    assert plan.geofence is not None and plan.rally is not None
    np.testing.assert_allclose(plan.geofence.lon, fence.lon, atol=1e-7)
    assert fence.n_vertices == 16 and fence.contains(plan.lon, plan.lat).all()
    assert fence.contains(lon_edges, lat_edges).all()  # the map's corners are on it
    np.testing.assert_allclose(
        [rally.lon[0], rally.lat[0]], [start["lon"], start["lat"]], atol=1e-7
    )
    mission_json = result["mission"]
    assert isinstance(mission_json, dict)
    route = mission_json["routes"]["route"]
    assert route["fits"] is True and 0 < route["length_m"] < mission_json["endurance"]["limit_m"]
    assert route["waypoints"] == len(plan.lon)


def test_start_in_the_western_hemisphere_is_accepted(maps: dict[str, Path], tmp_path: Path) -> None:
    """``--start LON,LAT`` with a negative longitude, written as the help shows it."""
    fmap = load_flood_map(maps["good"])
    lon, lat = fmap.to_lonlat(15, 14)
    value = f"{float(lon):.6f},{float(lat):.6f}"
    assert value.startswith("-")
    out = tmp_path / "x"
    proc = _swarm(
        "plan",
        "coverage",
        "--map",
        maps["good"],
        "--k",
        "2",
        "--json",
        "--start",
        value,
        "--out",
        out,
    )
    assert proc.returncode == 0, proc.stderr
    start = json.loads(proc.stdout)["start"]
    assert (start["row"], start["col"]) == (15, 14)


BAD_CASES = {
    "missing-map": (["--map", "{missing}"], "missing.tif"),
    "text-file-as-map": (["--map", "{text}"], "notes.tif"),
    "wrong-bands": (["--map", "{bands}"], "layout"),
    "no-flooded-cell": (["--map", "{dry}"], "no flooded cell"),
    "k-too-large": (["--map", "{good}", "--k", "1000"], "K=1000"),
    "start-cell-outside": (["--map", "{good}", "--start-cell", "30,2"], "outside"),
    "start-lonlat-outside": (["--map", "{good}", "--start=0,0"], "outside"),
    "start-on-forbidden": (
        ["--map", "{good}", "--nodata", "forbidden", "--start-cell", "0,0"],
        "forbidden",
    ),
    "alpha-one": (["--map", "{good}", "--alpha", "1.0"], "alpha"),
    "negative-budget": (["--map", "{good}", "--budget-km", "-1"], "--budget-km"),
    "amsl-without-dem": (
        ["--map", "{good}", "--alt-frame", "amsl"],
        "--alt-frame amsl needs --dem",
    ),
    "rally-outside-the-fence": (["--map", "{good}", "--rally", "0,0"], "rally point at lon 0.0"),
    "too-long-for-the-airframe": (["--map", "{good}", "--max-km", "0.1"], "limit 0.10 km"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_input_is_one_error_line_and_no_output(
    case: str, maps: dict[str, Path], tmp_path: Path
) -> None:
    argv, needle = BAD_CASES[case]
    args = [a.format(**{k: str(v) for k, v in maps.items()}) for a in argv]
    out = tmp_path / "out" / "x"
    k = [] if "--k" in args else ["--k", "3"]
    proc = _swarm("plan", "coverage", *args, *k, "--json", "--out", out)
    # 2: the input is wrong; 1: valid flags, but no mission fits the airframe (docs/cli.md)
    assert proc.returncode == (1 if case == "too-long-for-the-airframe" else 2), (
        proc.stdout, proc.stderr,
    )  # fmt: skip
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("swarm: error:")
    assert needle in lines[0]
    assert proc.stdout == ""
    assert not out.exists()
    assert not out.parent.exists()


def test_px4_and_a_mission_longer_than_allowed(maps: dict[str, Path], tmp_path: Path) -> None:
    """PX4: no ArduPilot text files, a notice says so; --allow-long: written, with a warning."""
    fmap = load_flood_map(maps["good"])
    lon, lat = (round(float(v), 6) for v in fmap.to_lonlat(3, 4))
    out = tmp_path / "px4"
    proc = _swarm(
        "plan", "coverage", "--map", maps["good"], "--k", "3", "--json", "--out", out,
        "--firmware", "px4", "--end", "land", "--max-km", "0.1", "--allow-long",
        "--rally", f"{lon},{lat}",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert sorted(result["files"]) == sorted(
        ["route.geojson", "route.plan", "routes.png", "metrics.json"]
    )
    lines = proc.stderr.strip().splitlines()
    assert any(ln.startswith("swarm: notice: --firmware px4: no .waypoints files") for ln in lines)
    (warning,) = [ln for ln in lines if ln.startswith("swarm: warning:")]
    assert "limit 0.10 km" in warning and "written because of --allow-long" in warning
    plan = json.loads((out / "route.plan").read_text())
    assert plan["mission"]["firmwareType"] == 12
    assert [it["command"] for it in plan["mission"]["items"]][
        :: len(plan["mission"]["items"]) - 1
    ] == [22, 21]
    assert plan["rallyPoints"]["points"] == [[lat, lon, 60.0]]
    assert result["mission"]["routes"]["route"]["fits"] is False


# --------------------------------------------------------------------------- experiment command


def test_experiment_command_on_a_small_map(maps: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "exp"
    proc = _swarm(
        "experiment", "coverage", "--map", maps["good"], "--k", "2", "4", "--seeds", "3",
        "--json", "--out", out, timeout=120.0,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["seeds"] == 3 and res["k"] == [2, 4]
    rows = {row["k"]: row for row in res["table"]}
    for k in (2, 4):
        cont, disc = rows[k]["continuous"], rows[k]["discrete"]
        for part in (cont, disc):
            for key in ("coverage_pct", "distance_cells"):
                s = part[key]
                assert s["q1"] <= s["median"] <= s["q3"]
        assert 0 < cont["coverage_pct"]["median"] <= 100
        # a route through K checkpoints in flooded cells covers at least those
        n_flooded = res["n_flooded"]
        assert disc["coverage_pct"]["q1"] >= 100.0 * k / n_flooded - 1e-9
        lo, hi = rows[k]["coverage_ratio_ci90"]  # the bootstrap interval holds the ratio
        assert lo <= rows[k]["coverage_ratio"] <= hi
    assert "90 % bootstrap interval" in (out / "table.md").read_text()
    # more checkpoints: longer routes
    assert (
        rows[4]["discrete"]["distance_cells"]["median"]
        >= rows[2]["discrete"]["distance_cells"]["median"]
    )
    assert "budgeted" not in res
    # --budget compares against the K = 10 route: without K = 10 it is refused
    bad = _swarm("experiment", "coverage", "--map", maps["good"], "--k", "2", "--budget")
    assert bad.returncode == 2 and "include 10 in --k" in bad.stderr
    table = (out / "table.md").read_text()
    assert table.count("\n| ") >= 3 and "| 4 |" in table
    assert json.loads((out / "results.json").read_text())["table"] == res["table"]


def test_experiment_command_rejects_k_above_the_flooded_cells(maps: dict[str, Path]) -> None:
    proc = _swarm("experiment", "coverage", "--map", maps["good"], "--k", "100000", "--seeds", "1")
    assert proc.returncode == 2
    assert proc.stderr.startswith("swarm: error:") and "K=100000" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_class_costs_flag(maps: dict[str, Path], tmp_path: Path) -> None:
    proc = _swarm(
        "plan", "coverage", "--map", maps["good"], "--k", "3", "--json", "--out", tmp_path / "c",
        "--class-costs", "dry=1,flooded=0.05,water=0.5,nodata=inf",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["class_costs"] == {"dry": 1.0, "flooded": 0.05, "water": 0.5, "nodata": None}
    bad = _swarm("plan", "coverage", "--map", maps["good"], "--class-costs", "flooded=-1")
    assert bad.returncode == 2 and "flooded" in bad.stderr and "Traceback" not in bad.stderr
    bad = _swarm("plan", "coverage", "--map", maps["good"], "--class-costs", "lake=0.2")
    assert bad.returncode == 2 and "lake" in bad.stderr


def test_metrics_carry_checkpoints_in_map_crs_and_lonlat(
    good_run: tuple[dict[str, object], Path],
) -> None:
    res, _ = good_run
    cps = res["checkpoints"]
    assert isinstance(cps, list) and len(cps) == 4  # depot + K = 3
    fm = load_flood_map(Path(str(res["map"])))
    for cp in cps:
        x, y = fm.cell_center_xy(np.array([cp["row"]]), np.array([cp["col"]]))
        lon, lat = fm.to_lonlat(np.array([cp["row"]]), np.array([cp["col"]]))
        assert cp["x"] == pytest.approx(float(x[0])) and cp["y"] == pytest.approx(float(y[0]))
        assert cp["lon"] == pytest.approx(float(lon[0])) and cp["lat"] == pytest.approx(
            float(lat[0])
        )
    assert res["crs"] == "EPSG:32611"


# --------------------------------------------------------------------------- conventions

#: Every error class of the project and its exit code: 2, usage (the command line or a
#: file it names is wrong), 1, runtime (the work failed). A new class must be put here.
EXIT_CODES = {
    "SwarmError": 1, "InputError": 2, "MapError": 2, "CostMapError": 2, "GeodesicError": 1,
    "RoutingError": 1, "InfeasibleError": 1, "BusError": 1, "BusConfigError": 2,
    "KeyExprError": 2, "MessageError": 2, "DecodeError": 1, "KeysError": 2, "PCEError": 1,
    "DatabaseError": 1, "DatabaseFileError": 2, "WorldError": 1, "SimError": 1, "ClusterError": 1,
    "AgentConfigError": 2, "ReportError": 2, "ReadRefused": 1, "OutboxError": 1,
    "OutboxFileError": 2, "VehicleError": 1, "VehicleLinkError": 1, "MissionRejected": 1,
    "StoreError": 1, "ClaimError": 2, "StoreFileError": 2, "ExportError": 1,
}  # fmt: skip


def test_every_error_class_has_its_exit_code() -> None:
    import importlib
    import pkgutil

    import agents
    import ground_station
    import swarm
    from swarm.errors import SwarmError, exit_code

    for pkg in (swarm, agents, ground_station):
        for mod in pkgutil.walk_packages(pkg.__path__, f"{pkg.__name__}."):
            if "dashboard" not in mod.name and not mod.name.split(".")[-1].startswith("_"):
                importlib.import_module(mod.name)
    found: dict[str, type[SwarmError]] = {}
    todo = [SwarmError]
    while todo:
        cls = todo.pop()
        found[cls.__name__] = cls
        todo.extend(cls.__subclasses__())
    assert set(found) == set(EXIT_CODES), "decide the exit code of: " + ", ".join(
        sorted(set(found) ^ set(EXIT_CODES))
    )
    for name, cls in found.items():
        exc = cls.__new__(cls)
        assert exit_code(exc) == EXIT_CODES[name], name


def test_version_is_the_installed_distributions() -> None:
    from importlib.metadata import version

    proc = _swarm("--version")
    assert (proc.returncode, proc.stdout) == (0, f"swarm {version('floodswarm')}\n")


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    from swarm.cli import main

    with pytest.raises(SystemExit) as info:
        main([*argv, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def test_help_shows_the_defaults_that_mean_something(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "300")  # one line per option
    commands = [(), ("plan", "coverage"), ("ground",), ("ground", "ensemble"), ("sim",),
                ("world",), ("agent",), ("keys", "init"), ("experiment", "coverage"),
                ("experiment", "sensing")]  # fmt: skip
    pages = {c: _help(capsys, *c) for c in commands}
    for command, text in pages.items():
        assert "(default: None)" not in text and "(default: False)" not in text, command
        assert "-v, --verbose" in text and "-q, --quiet" in text, command
    lines: dict[str, str] = {}  # option -> its entry, continuation lines joined
    for ln in pages[("ground",)].splitlines():
        if ln.startswith("  -"):
            key = ln.split()[0].rstrip(",")
            lines[key] = ln.strip()
        elif ln.startswith("      ") and lines:
            lines[key] += " " + ln.strip()
    assert lines["--members"].endswith("default: 40")  # no help text: the default alone
    assert lines["--estimate-period"].endswith("s between estimates (default: 1.0)")
    assert lines["--database"].endswith("(default: build one)")  # said by the help itself
    assert "default" not in lines["--json"]  # a flag that is off
    assert "--version" in pages[()]


def test_verbose_and_quiet_set_the_level_here_and_for_children(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import logging

    from swarm.cli import main

    monkeypatch.delenv("SWARM_LOG", raising=False)
    root = logging.getLogger()
    monkeypatch.setattr(root, "level", root.level)  # restored after the test
    missing = str(tmp_path / "nope.json5")
    for flags, level in ((["-v"], "INFO"), (["-vv"], "DEBUG"), (["-q"], "ERROR")):
        # a quick usage error after the logging is set up: a bus settings file not there
        assert main(["world", *flags, "--bus-config", missing]) == 2
        assert os.environ["SWARM_LOG"] == level  # what the processes it starts inherit
        assert root.level == getattr(logging, level)
        assert "nope.json5" in capsys.readouterr().err
    monkeypatch.setenv("SWARM_LOG", "loud")
    assert main(["world", "--bus-config", missing]) == 2
    assert "SWARM_LOG 'loud': not a log level" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["-v", "world", "-q"])
    assert info.value.code == 2  # -v and -q together: a usage error


def test_a_run_that_fails_exits_1_and_a_bad_input_file_2(
    maps: dict[str, Path], tmp_path: Path
) -> None:
    proc = _swarm("plan", "coverage", "--map", maps["good"], "--k", "3", "--budget-km", "0.001",
                  "--out", tmp_path / "o")  # fmt: skip
    assert proc.returncode == 1, proc.stderr  # the flags are fine; no route fits the budget
    assert proc.stderr.startswith("swarm: error: no checkpoint can be visited")
    proc = _swarm("ground", "--database", maps["text"], "--listen", "tcp/127.0.0.1:0",
                  "--dashboard", "off", "--data-dir", tmp_path / "g")  # fmt: skip
    assert proc.returncode == 2, proc.stderr  # a --database that is not one
    assert proc.stderr == f"swarm: error: {maps['text']}: not an HDF5 file\n"


def test_docs_list_every_environment_variable() -> None:
    from agents.config import AGENT_ENV
    from swarm.bus.config import ENV

    table = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()
    for name in (*ENV, *AGENT_ENV, "FLOODSWARM_MISSION", "FLOODSWARM_OPERATOR_TOKEN",
                 "FLOODSWARM_SCHEDULER"):  # fmt: skip
        assert f"| `{name}` |" in table, f"docs/cli.md does not list {name}"
