"""Tests of :mod:`swarm.routing.missions`: file formats, parsers and simplification."""

from __future__ import annotations

import copy
import itertools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm.errors import InputError, RoutingError
from swarm.routing.missions import (
    read_qgc_plan,
    read_wpl,
    simplify_lonlat,
    write_geojson,
    write_qgc_plan,
    write_wpl,
)

HOME = (-77.95, 34.25, 12.5)  # lon, lat, alt AMSL (Cape Fear valley)
LON = np.array([-77.9400000012, -77.93, -77.925])
LAT = np.array([34.2600000049, 34.27, 34.265])
ALT = np.array([40.0, 45.25, 50.0])


def _plan(tmp_path: Path, **kw: Any) -> dict[str, Any]:
    path = write_qgc_plan(tmp_path / "m.plan", LON, LAT, altitude_m=ALT, home=HOME, **kw)
    doc: dict[str, Any] = json.loads(path.read_text())
    return doc


# --------------------------------------------------------------------------- QGC .plan


def test_plan_structure_key_by_key(tmp_path: Path) -> None:
    doc = _plan(tmp_path, cruise_speed_m_s=8.0, takeoff_alt_m=30.0, accept_radius_m=2.0)
    assert set(doc) == {
        "fileType",
        "version",
        "groundStation",
        "mission",
        "geoFence",
        "rallyPoints",
    }
    assert doc["fileType"] == "Plan"
    assert doc["version"] == 1
    assert doc["groundStation"] == "floodswarm"
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert doc["rallyPoints"] == {"points": [], "version": 2}

    mission = doc["mission"]
    assert set(mission) == {
        "version",
        "firmwareType",
        "vehicleType",
        "cruiseSpeed",
        "hoverSpeed",
        "plannedHomePosition",
        "items",
    }
    assert mission["version"] == 2
    assert mission["firmwareType"] == 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mission["vehicleType"] == 2  # MAV_TYPE_QUADROTOR
    assert mission["cruiseSpeed"] == 8.0
    assert mission["hoverSpeed"] == 8.0
    assert mission["plannedHomePosition"] == [34.25, -77.95, 12.5]  # lat, lon, alt

    items = mission["items"]
    assert len(items) == 1 + 3 + 1
    item_keys = {"autoContinue", "command", "doJumpId", "frame", "params", "type"}
    for k, item in enumerate(items, start=1):
        assert set(item) == item_keys
        assert item["type"] == "SimpleItem"
        assert item["autoContinue"] is True
        assert item["doJumpId"] == k
        assert len(item["params"]) == 7
    takeoff, *waypoints, rtl = items
    assert (takeoff["command"], takeoff["frame"]) == (22, 3)
    assert takeoff["params"] == [0.0, 0.0, 0.0, None, 34.25, -77.95, 30.0]
    for item, x, y, z in zip(waypoints, LON, LAT, ALT, strict=True):
        assert item["command"] == 16  # MAV_CMD_NAV_WAYPOINT
        assert item["frame"] == 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
        # [hold, acceptRadius, passRadius, yaw, lat, lon, alt]
        assert item["params"] == [0.0, 2.0, 0.0, None, round(y, 8), round(x, 8), z]
    assert waypoints[0]["params"][4:6] == [34.26, -77.94]  # rounded to 8 decimals
    assert (rtl["command"], rtl["frame"]) == (20, 2)
    assert rtl["params"] == [0.0] * 7


def test_plan_px4_without_rtl(tmp_path: Path) -> None:
    doc = _plan(tmp_path, firmware="px4", return_to_launch=False, hover_speed_m_s=4.0)
    assert doc["mission"]["firmwareType"] == 12  # MAV_AUTOPILOT_PX4
    assert doc["mission"]["hoverSpeed"] == 4.0
    assert [it["command"] for it in doc["mission"]["items"]] == [16, 16, 16]


def test_plan_round_trip(tmp_path: Path) -> None:
    path = write_qgc_plan(
        tmp_path / "m.plan", LON, LAT, altitude_m=ALT, home=HOME, takeoff_alt_m=25.0
    )
    got = read_qgc_plan(path)
    np.testing.assert_array_equal(got.lon, np.round(LON, 8))
    np.testing.assert_array_equal(got.lat, np.round(LAT, 8))
    np.testing.assert_array_equal(got.alt_m, ALT)
    assert got.home == HOME
    assert got.takeoff_alt_m == 25.0
    assert got.return_to_launch is True


def test_plan_scalar_altitude_and_two_value_home(tmp_path: Path) -> None:
    path = write_qgc_plan(tmp_path / "m.plan", LON, LAT, altitude_m=60, home=HOME[:2])
    got = read_qgc_plan(path)
    np.testing.assert_array_equal(got.alt_m, [60.0, 60.0, 60.0])
    assert got.home == (HOME[0], HOME[1], 0.0)
    assert got.takeoff_alt_m is None


def _set(path: tuple[Any, ...], value: Any) -> Callable[[dict[str, Any]], None]:
    def mutate(doc: dict[str, Any]) -> None:
        obj = doc
        for key in path[:-1]:
            obj = obj[key]
        obj[path[-1]] = value

    return mutate


def _delete(path: tuple[Any, ...]) -> Callable[[dict[str, Any]], None]:
    def mutate(doc: dict[str, Any]) -> None:
        obj = doc
        for key in path[:-1]:
            obj = obj[key]
        del obj[path[-1]]

    return mutate


ITEMS = ("mission", "items")


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set(("fileType",), "Mission"), "'fileType' is 'Mission', expected 'Plan'"),
        (_set(("version",), 2), "'version' is 2, expected 1"),
        (_delete(("mission",)), "'mission' is missing"),
        (_set(("mission", "version"), 1), "'mission.version' is 1, expected 2"),
        (_delete(("mission", "firmwareType")), "firmwareType is missing"),
        (_set(("mission", "plannedHomePosition"), [1.0, 2.0]), "plannedHomePosition must be"),
        (_set(ITEMS, []), "mission.items is missing, not a list, or empty"),
        (_set((*ITEMS, 1, "type"), "ComplexItem"), r"items\[1\]: type 'ComplexItem'"),
        (_set((*ITEMS, 1, "params"), [0, 0, 0]), r"items\[1\]: 'params' must be a list of 7"),
        (_set((*ITEMS, 1, "params", 4), "34.2"), r"items\[1\]: 'params' holds a value"),
        (_delete((*ITEMS, 0, "command")), r"items\[0\]: 'command' is missing"),
        (_set((*ITEMS, 0, "autoContinue"), 1), r"items\[0\]: 'autoContinue'"),
        (_set((*ITEMS, 2, "command"), 178), r"items\[2\]: command 178 is not supported"),
        (_set((*ITEMS, 2, "frame"), 0), r"items\[2\]: frame 0 is not supported"),
        (_set((*ITEMS, 0, "command"), 20), r"items\[1\]: item after MAV_CMD_NAV_RETURN"),
        (_set((*ITEMS, 1, "params", 4), 95.0), r"items\[1\]: lat 95.0 / lon .* out of range"),
    ],
)
def test_plan_malformed(
    tmp_path: Path, mutate: Callable[[dict[str, Any]], None], message: str
) -> None:
    doc = copy.deepcopy(_plan(tmp_path))
    mutate(doc)
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(doc))
    with pytest.raises(RoutingError, match=message):
        read_qgc_plan(path)


def test_plan_not_json_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "bad.plan"
    path.write_text('{"fileType": "Plan",\n  "version": }')
    with pytest.raises(RoutingError, match=r"bad\.plan: not valid JSON \(line 2"):
        read_qgc_plan(path)
    with pytest.raises(RoutingError, match="no such file"):
        read_qgc_plan(tmp_path / "none.plan")


# --------------------------------------------------------------------------- WPL


def _wpl_lines(tmp_path: Path, **kw: Any) -> list[list[str]]:
    path = write_wpl(tmp_path / "m.waypoints", LON, LAT, altitude_m=ALT, home=HOME, **kw)
    text = path.read_text()
    assert text.endswith("\n")
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    return [line.split("\t") for line in lines[1:]]


def test_wpl_line_format(tmp_path: Path) -> None:
    rows = _wpl_lines(tmp_path, accept_radius_m=1.5)
    assert len(rows) == 1 + 3 + 1
    assert all(len(r) == 12 for r in rows)
    assert [int(r[0]) for r in rows] == list(range(len(rows)))
    home, *wps, rtl = rows
    # INDEX CURRENT_WP COORD_FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE
    assert home == [
        "0",
        "1",
        "0",
        "16",
        *["0.00000000"] * 4,
        "34.25000000",
        "-77.95000000",
        "12.500",
        "1",
    ]
    for r, x, y, z in zip(wps, LON, LAT, ALT, strict=True):
        assert r[1:4] == ["0", "3", "16"]
        assert r[4:8] == ["0.00000000", "1.50000000", "0.00000000", "0.00000000"]
        assert r[8] == f"{y:.8f}" and r[9] == f"{x:.8f}"
        assert float(r[10]) == z
        assert r[11] == "1"
    assert wps[0][8:10] == ["34.26000000", "-77.94000000"]
    assert rtl[1:4] == ["0", "2", "20"]


def test_wpl_rounds_to_eight_decimals(tmp_path: Path) -> None:
    # Truncation would give 34.12345678 and -77.98765432.
    path = write_wpl(
        tmp_path / "r.waypoints", [-77.987654326], [34.123456789], altitude_m=30, home=HOME
    )
    fields = path.read_text().splitlines()[2].split("\t")
    assert fields[8:10] == ["34.12345679", "-77.98765433"]


def test_wpl_round_trip_with_takeoff(tmp_path: Path) -> None:
    path = write_wpl(
        tmp_path / "m.waypoints", LON, LAT, altitude_m=ALT, home=HOME, takeoff_alt_m=20
    )
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:]]
    assert rows[1][1:4] == ["0", "3", "22"]
    got = read_wpl(path)
    np.testing.assert_array_equal(got.lon, np.round(LON, 8))
    np.testing.assert_array_equal(got.lat, np.round(LAT, 8))
    np.testing.assert_array_equal(got.alt_m, ALT)
    assert got.home == HOME
    assert got.takeoff_alt_m == 20.0
    assert got.return_to_launch is True


def _good_wpl(tmp_path: Path) -> list[str]:
    path = write_wpl(tmp_path / "m.waypoints", LON, LAT, altitude_m=ALT, home=HOME)
    return path.read_text().splitlines()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda ls: ["QGC WPL 120", *ls[1:]], "header is 'QGC WPL 120'"),
        (lambda ls: [ls[0], ls[1].replace("\t", " ", 1), *ls[2:]], "line 2 has 11 tab-sep"),
        (lambda ls: [*ls[:2], ls[2] + "\t0", *ls[3:]], "line 3 has 13 tab-separated"),
        (lambda ls: [*ls[:2], *ls[3:]], "line 3: index 2, expected 1"),
        (lambda ls: [*ls[:2], ls[2].replace("34.26", "3x.26"), *ls[3:]], "line 3: bad number"),
        (lambda ls: [ls[0], "0\t1\t3" + ls[1][5:], *ls[2:]], "home .* must be command 16"),
        (lambda ls: [*ls[:2], ls[2].replace("\t3\t16\t", "\t0\t16\t"), *ls[3:]], "frame 0"),
        (lambda ls: ls[:1], "no mission items"),
        (lambda ls: ls[:2], "no MAV_CMD_NAV_WAYPOINT"),
    ],
)
def test_wpl_malformed(
    tmp_path: Path, edit: Callable[[list[str]], list[str]], message: str
) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text("\n".join(edit(_good_wpl(tmp_path))) + "\n")
    with pytest.raises(RoutingError, match=message):
        read_wpl(path)


# --------------------------------------------------------------------------- GeoJSON


def test_geojson_routes_and_checkpoints(tmp_path: Path) -> None:
    path = write_geojson(
        tmp_path / "r.geojson",
        {"uav0": (LON, LAT), "uav1": (LON[::-1], LAT[::-1])},
        checkpoints=(LON[[2, 0]], LAT[[2, 0]]),
        properties={"uav1": {"length_m": np.float64(1234.5), "color": "red"}},
    )
    doc = json.loads(path.read_text())
    assert set(doc) == {"type", "features"}
    assert doc["type"] == "FeatureCollection"
    routes = [f for f in doc["features"] if f["properties"]["kind"] == "route"]
    points = [f for f in doc["features"] if f["properties"]["kind"] == "checkpoint"]
    assert len(routes) == 2 and len(points) == 2
    for f in doc["features"]:
        assert set(f) == {"type", "geometry", "properties"}
        assert f["type"] == "Feature"
    r0, r1 = routes
    assert r0["geometry"]["type"] == "LineString"
    assert r0["geometry"]["coordinates"] == [
        [round(x, 8), round(y, 8)] for x, y in zip(LON, LAT, strict=True)
    ]  # [lon, lat] order
    assert r0["properties"] == {"kind": "route", "name": "uav0", "n_vertices": 3}
    assert r1["properties"] == {
        "kind": "route",
        "name": "uav1",
        "n_vertices": 3,
        "length_m": 1234.5,
        "color": "red",
    }
    assert [p["properties"]["order"] for p in points] == [0, 1]
    assert points[0]["geometry"] == {"type": "Point", "coordinates": [LON[2], LAT[2]]}
    assert points[1]["geometry"]["coordinates"] == [round(LON[0], 8), round(LAT[0], 8)]


def test_geojson_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"tracks\['a'\]: a LineString needs >= 2"):
        write_geojson(tmp_path / "x.geojson", {"a": ([1.0], [2.0])})
    with pytest.raises(InputError, match="properties: no route named 'b'"):
        write_geojson(tmp_path / "x.geojson", {"a": (LON, LAT)}, properties={"b": {}})
    with pytest.raises(InputError, match="lat in"):
        write_geojson(tmp_path / "x.geojson", {"a": (LAT, LON * 2)})


def test_writers_validate_arguments(tmp_path: Path) -> None:
    out = tmp_path / "m.plan"
    with pytest.raises(InputError, match="altitude_m"):
        write_qgc_plan(out, LON, LAT, altitude_m=[1.0, 2.0], home=HOME)
    with pytest.raises(InputError, match="firmware"):
        write_qgc_plan(out, LON, LAT, altitude_m=30, home=HOME, firmware="inav")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="home"):
        write_wpl(out, LON, LAT, altitude_m=30, home=(1.0,))
    with pytest.raises(InputError, match="equal length"):
        write_wpl(out, LON, LAT[:2], altitude_m=30, home=HOME)
    with pytest.raises(RoutingError, match="cannot write"):
        write_wpl(tmp_path / "no" / "dir.waypoints", LON, LAT, altitude_m=30, home=HOME)


# --------------------------------------------------------------------------- simplification

LON0, LAT0 = -78.0, 34.3


def _enu(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """East/north metres of lon/lat on a plane tangent to WGS84 at (LON0, LAT0), via ECEF."""
    a, inv_f = 6378137.0, 298.257223563
    e2 = (2.0 - 1.0 / inv_f) / inv_f

    def ecef(lo: np.ndarray, la: np.ndarray) -> np.ndarray:
        lo, la = np.radians(lo), np.radians(la)
        n = a / np.sqrt(1.0 - e2 * np.sin(la) ** 2)
        return np.stack(
            [n * np.cos(la) * np.cos(lo), n * np.cos(la) * np.sin(lo), n * (1 - e2) * np.sin(la)]
        )

    p = ecef(lon, lat) - ecef(np.array([LON0]), np.array([LAT0]))
    lo0, la0 = np.radians(LON0), np.radians(LAT0)
    east = np.array([-np.sin(lo0), np.cos(lo0), 0.0])
    north = np.array([-np.sin(la0) * np.cos(lo0), -np.sin(la0) * np.sin(lo0), np.cos(la0)])
    return np.stack([east @ p, north @ p], axis=1)


def _noisy_route(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """~400 vertices along 4 legs of ~1 km with 90/45-degree turns and +-2 m noise."""
    corners = np.array([[0, 0], [1000, 0], [1000, 1200], [200, 1900], [200, 900]], float)
    pts = [corners[0]]
    corner_idx = [0]
    for p, q in itertools.pairwise(corners):
        t = np.linspace(0.0, 1.0, 101)[1:]
        pts.extend(p + t[:, None] * (q - p))
        corner_idx.append(len(pts) - 1)
    xy = np.array(pts)
    rng = np.random.default_rng(seed)
    noise = rng.uniform(-2.0, 2.0, xy.shape)
    noise[corner_idx] = 0.0
    xy = xy + noise
    # Local linearised inverse (good to centimetres over 2 km); the test measures with ECEF.
    a, e2 = 6378137.0, 0.00669437999014
    s = np.sin(np.radians(LAT0))
    n_rad = a / np.sqrt(1 - e2 * s * s)
    m_rad = a * (1 - e2) / (1 - e2 * s * s) ** 1.5
    lon = LON0 + np.degrees(xy[:, 0] / (n_rad * np.cos(np.radians(LAT0))))
    lat = LAT0 + np.degrees(xy[:, 1] / m_rad)
    return lon, lat, np.array(corner_idx)


def _max_dropped_distance(lon: np.ndarray, lat: np.ndarray, kept: np.ndarray) -> float:
    """Largest distance (m) of a dropped vertex from the kept segment spanning it."""
    xy = _enu(lon, lat)
    worst = 0.0
    for i, j in itertools.pairwise(kept):
        a, b = xy[i], xy[j]
        p = xy[i + 1 : j]
        if p.size == 0:
            continue
        v = b - a
        t = np.clip((p - a) @ v / (v @ v), 0.0, 1.0)
        d = np.linalg.norm(p - (a + t[:, None] * v), axis=1)
        worst = max(worst, float(d.max()))
    return worst


def test_simplify_keeps_exactly_the_corners_of_a_noisy_polyline() -> None:
    lon, lat, corners = _noisy_route()
    kept = simplify_lonlat(lon, lat, 10.0)
    np.testing.assert_array_equal(kept, corners)
    assert _max_dropped_distance(lon, lat, kept) <= 10.0


@pytest.mark.parametrize("tol", [0.5, 1.0, 2.5, 25.0, 400.0])
def test_simplify_every_dropped_vertex_within_tolerance(tol: float) -> None:
    lon, lat, _ = _noisy_route(seed=7)
    kept = simplify_lonlat(lon, lat, tol)
    assert kept[0] == 0 and kept[-1] == lon.size - 1
    assert np.all(np.diff(kept) > 0)
    assert _max_dropped_distance(lon, lat, kept) <= tol * (1 + 1e-6) + 1e-3


def test_simplify_fewer_vertices_for_larger_tolerance() -> None:
    lon, lat, _ = _noisy_route(seed=2)
    counts = [simplify_lonlat(lon, lat, tol).size for tol in (0.25, 1.0, 3.0, 100.0, 5000.0)]
    assert counts == sorted(counts, reverse=True)
    assert counts[0] > 100 and counts[-1] == 2


def test_simplify_keeps_forced_indices() -> None:
    lon, lat, corners = _noisy_route(seed=3)
    forced = np.array([17, 150, 151, -2])
    kept = simplify_lonlat(lon, lat, 10.0, keep=forced)
    assert set(kept.tolist()) == set(corners.tolist()) | {17, 150, 151, lon.size - 2}
    assert _max_dropped_distance(lon, lat, kept) <= 10.0


def test_simplify_small_and_bad_inputs() -> None:
    np.testing.assert_array_equal(simplify_lonlat([1.0], [2.0], 5.0), [0])
    np.testing.assert_array_equal(simplify_lonlat([1.0, 1.1], [2.0, 2.0], 5.0), [0, 1])
    zigzag_lon = LON0 + np.array([0.0, 0.001, 0.002, 0.003])
    zigzag_lat = LAT0 + np.array([0.0, 0.001, 0.0, 0.001])
    np.testing.assert_array_equal(simplify_lonlat(zigzag_lon, zigzag_lat, 0.0), [0, 1, 2, 3])
    with pytest.raises(InputError, match="tolerance_m"):
        simplify_lonlat(zigzag_lon, zigzag_lat, -1.0)
    with pytest.raises(InputError, match="keep"):
        simplify_lonlat(zigzag_lon, zigzag_lat, 1.0, keep=[4])
    with pytest.raises(InputError, match="finite"):
        simplify_lonlat([0.0, np.nan], [0.0, 0.0], 1.0)
