"""Tests of :mod:`swarm.geodesic.maps` on the real data sets and on written files.

The Sen1Floods11 and MCDWD files are not bundled with the package; their tests look
for them in ``$FLOODSWARM_SHARED_DATA`` (default: ``shared/data`` next to the
repository) and are skipped when they are absent. Expected counts and bounds come
from the ``SOURCE.md`` file of each data set.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine

from swarm.errors import MapError
from swarm.geodesic.maps import (
    FloodMap,
    bundled_map_path,
    load_bundled_map,
    load_flood_map,
    write_two_mask_geotiff,
)

SHARED_DATA = Path(
    os.environ.get(
        "FLOODSWARM_SHARED_DATA",
        Path(__file__).resolve().parents[3].parent / "shared" / "data",
    )
)
SEN1_LABEL = SHARED_DATA / "sen1floods11-spain-7370579" / "Spain_7370579_LabelHand.tif"
MCDWD_TILE = SHARED_DATA / "mcdwd-nrt-h00v03" / "MCDWD_L3_F1C_NRT.A2025353.h00v03.061.tif"

# WGS84 ellipsoid, written out here so the expected values do not come from the module.
A = 6378137.0
INV_F = 298.257223563


def _ecef(lon_deg: np.ndarray, lat_deg: np.ndarray) -> np.ndarray:
    """Geodetic (h = 0) to Earth-centred Cartesian coordinates on WGS84, metres."""
    e2 = (2.0 - 1.0 / INV_F) / INV_F
    lon, lat = np.radians(lon_deg), np.radians(lat_deg)
    n = A / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.stack(
        [n * np.cos(lat) * np.cos(lon), n * np.cos(lat) * np.sin(lon), n * (1 - e2) * np.sin(lat)]
    )


def _chord_m(lon1: float, lat1: float, lon2: float, lat2: float) -> float:
    p = _ecef(np.array([lon1, lon2]), np.array([lat1, lat2]))
    return float(np.linalg.norm(p[:, 0] - p[:, 1]))


def _masks_from_raw(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f, w, nodata of a GFD file following SOURCE.md's recipe, read with rasterio."""
    with rasterio.open(path) as ds:
        bands = dict(zip(ds.descriptions, ds.read(), strict=True))
    flooded, jrc = bands["flooded"], bands["jrc_perm_water"]
    valid = np.isfinite(flooded)
    w = valid & (jrc == 1)
    f = valid & (flooded == 1) & ~w
    return f, w, ~valid


@pytest.fixture(scope="module")
def florence() -> FloodMap:
    return load_bundled_map()


def _needs(path: Path) -> None:
    if not path.is_file():
        pytest.skip(f"data file not present: {path} (set FLOODSWARM_SHARED_DATA)")


# --------------------------------------------------------------------------- Florence (GFD)


def test_bundled_path_is_the_packaged_file() -> None:
    path = bundled_map_path()
    assert path.name == "florence_capefear_512.tif"
    assert path.is_file()
    assert (path.parent / "FLORENCE_ATTRIBUTION.md").is_file()


def test_florence_masks_match_source_counts_and_recipe(florence: FloodMap) -> None:
    f, w, nodata = _masks_from_raw(bundled_map_path())
    # SOURCE.md: "In the window: 2673 flooded (f) pixels, 6029 permanent-water (w) pixels".
    assert int(f.sum()) == 2673
    assert int(w.sum()) == 6029
    assert florence.layout == "gfd"
    assert florence.shape == (512, 512)
    assert florence.n_flooded == 2673
    assert florence.n_water == 6029
    np.testing.assert_array_equal(florence.flooded, f)
    np.testing.assert_array_equal(florence.water, w)
    np.testing.assert_array_equal(florence.nodata, nodata)
    assert not np.any(florence.flooded & florence.water)


def test_florence_auto_detects_gfd() -> None:
    assert load_flood_map(bundled_map_path()).layout == "gfd"


def test_florence_crs_and_transform(florence: FloodMap) -> None:
    assert florence.crs == "EPSG:4326"
    a, b, c, d, e, f = florence.transform
    assert a == pytest.approx(0.0022457882, rel=1e-7)
    assert e == pytest.approx(-0.0022457882, rel=1e-7)
    assert b == 0.0 and d == 0.0
    assert (c, f) == pytest.approx((-78.6385, 35.0523), abs=1e-4)


def test_florence_cell_size_at_map_centre(florence: FloodMap) -> None:
    step = florence.transform[0]
    lat_c = florence.transform[5] + florence.transform[4] * 256  # centre latitude
    assert lat_c == pytest.approx(34.477, abs=1e-3)
    # Independent: straight-line distance between points one cell apart on the ellipsoid.
    dx_expected = _chord_m(-78.0 - step / 2, lat_c, -78.0 + step / 2, lat_c)
    dy_expected = _chord_m(-78.0, lat_c - step / 2, -78.0, lat_c + step / 2)
    dx, dy = florence.cell_size_m
    assert dx == pytest.approx(dx_expected, rel=1e-6)
    assert dy == pytest.approx(dy_expected, rel=1e-6)
    assert dx == pytest.approx(206.3, abs=0.5)
    assert dy == pytest.approx(249.1, abs=0.5)


def test_florence_corner_lonlat_matches_source_bounds(florence: FloodMap) -> None:
    # Outer corners are half a cell beyond the corner cell centres.
    lon, lat = florence.to_lonlat([-0.5, 511.5], [-0.5, 511.5])
    np.testing.assert_allclose(lon, [-78.6385, -77.4887], atol=1e-4)
    np.testing.assert_allclose(lat, [35.0523, 33.9024], atol=1e-4)
    # Integer indices are cell centres.
    lon0, lat0 = florence.to_lonlat(0, 0)
    step = florence.transform[0]
    assert float(lon0) == pytest.approx(florence.transform[2] + step / 2, abs=1e-12)
    assert float(lat0) == pytest.approx(florence.transform[5] - step / 2, abs=1e-12)


@pytest.mark.parametrize(
    ("rows", "cols", "expected", "bounds"),
    [
        # SOURCE.md windows of the original, shifted by the window offset (1100, 1850).
        ((284, 384), (214, 314), (0, 8933, 452, 615), (-78.158, -77.933, 34.190, 34.414)),
        ((215, 415), (170, 370), (361, 37352, 939, 1348), (-78.257, -77.808, 34.120, 34.569)),
    ],
)
def test_window_counts_and_bounds_match_source(
    florence: FloodMap,
    rows: tuple[int, int],
    cols: tuple[int, int],
    expected: tuple[int, int, int, int],
    bounds: tuple[float, float, float, float],
) -> None:
    sub = florence.window(rows[0], rows[1], cols[0], cols[1])
    n_nodata, n_dry, n_f, n_w = expected
    dry = ~(sub.flooded | sub.water | sub.nodata)
    assert (int(sub.nodata.sum()), int(dry.sum()), sub.n_flooded, sub.n_water) == expected
    assert sub.shape == (rows[1] - rows[0], cols[1] - cols[0])
    h, w = sub.shape
    lon, lat = sub.to_lonlat([h - 0.5, -0.5], [-0.5, w - 0.5])
    np.testing.assert_allclose([lon[0], lon[1], lat[0], lat[1]], bounds, atol=1e-3)
    assert n_nodata + n_dry + n_f + n_w == h * w


def test_window_shifts_transform_and_copies(florence: FloodMap) -> None:
    sub = florence.window(10, 50, 20, 90)
    np.testing.assert_array_equal(sub.flooded, florence.flooded[10:50, 20:90])
    np.testing.assert_array_equal(sub.water, florence.water[10:50, 20:90])
    x_sub, y_sub = sub.cell_center_xy([0, 39.25], [0, 69.5])
    x_map, y_map = florence.cell_center_xy([10, 49.25], [20, 89.5])
    np.testing.assert_allclose(x_sub, x_map, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y_sub, y_map, rtol=0, atol=1e-12)
    assert not np.shares_memory(sub.flooded, florence.flooded)
    # The cell size is taken at the window's own centre latitude.
    assert sub.cell_size_m[1] == pytest.approx(florence.cell_size_m[1], rel=1e-3)
    assert sub.cell_size_m[0] != florence.cell_size_m[0]


@pytest.mark.parametrize("bounds", [(0, 0, 0, 10), (0, 513, 0, 10), (-1, 5, 0, 10), (5, 4, 0, 1)])
def test_window_out_of_range_raises(florence: FloodMap, bounds: tuple[int, ...]) -> None:
    with pytest.raises(MapError, match="window"):
        florence.window(*bounds)


def test_lonlat_round_trip_geographic(florence: FloodMap) -> None:
    rng = np.random.default_rng(1)
    rows = rng.uniform(-0.5, 511.5, 200)
    cols = rng.uniform(-0.5, 511.5, 200)
    lon, lat = florence.to_lonlat(rows, cols)
    r2, c2 = florence.from_lonlat(lon, lat)
    np.testing.assert_allclose(r2, rows, atol=1e-9)
    np.testing.assert_allclose(c2, cols, atol=1e-9)


def test_cell_center_xy_broadcasts_and_keeps_shape(florence: FloodMap) -> None:
    rows, cols = np.mgrid[0:3, 0:4]
    x, y = florence.cell_center_xy(rows, cols)
    assert x.shape == y.shape == (3, 4)
    lon, _ = florence.to_lonlat(rows[:, :1], cols[:1, :])
    assert lon.shape == (3, 4)
    np.testing.assert_allclose(np.diff(x, axis=1), florence.transform[0])
    np.testing.assert_allclose(np.diff(y, axis=0), florence.transform[4])


# --------------------------------------------------------------------------- Sen1Floods11


def test_sen1floods11_label_counts() -> None:
    _needs(SEN1_LABEL)
    m = load_flood_map(SEN1_LABEL)
    # SOURCE.md: -1 no data 99 px, 0 not water 192,010 px, 1 water 70,035 px.
    assert m.layout == "sen1floods11"
    assert m.n_flooded == 70035
    assert int(m.nodata.sum()) == 99
    assert m.n_water == 0
    assert int((~(m.flooded | m.nodata)).sum()) == 192010
    assert m.crs == "EPSG:4326"
    lon, lat = m.to_lonlat([-0.5, 511.5], [-0.5, 511.5])
    np.testing.assert_allclose(lon, [-0.78189, -0.73590], atol=1e-5)
    np.testing.assert_allclose(lat, [38.12881, 38.08282], atol=1e-5)
    assert m.cell_size_m == pytest.approx((7.88, 9.97), abs=0.01)


def test_sen1floods11_with_separate_water_mask(tmp_path: Path) -> None:
    _needs(SEN1_LABEL)
    with rasterio.open(SEN1_LABEL) as ds:
        profile = ds.profile
        label = ds.read(1)
    water = np.zeros(label.shape, dtype=np.uint8)
    water[480:, :] = 1  # a "river" along the southern edge
    profile.update(dtype="uint8", count=1, nodata=None)
    wpath = tmp_path / "jrc.tif"
    with rasterio.open(wpath, "w", **profile) as dst:
        dst.write(water, 1)
    m = load_flood_map(SEN1_LABEL, water_path=wpath)
    valid = label != -1
    np.testing.assert_array_equal(m.water, valid & (water == 1))
    np.testing.assert_array_equal(m.flooded, (label == 1) & (water == 0))
    assert not np.any(m.flooded & m.water)


def test_water_mask_on_another_grid_is_rejected(tmp_path: Path) -> None:
    _needs(SEN1_LABEL)
    wpath = tmp_path / "small.tif"
    with rasterio.open(
        wpath,
        "w",
        driver="GTiff",
        height=4,
        width=4,
        count=1,
        dtype="uint8",
        crs="EPSG:4326",
        transform=Affine(0.5, 0, 10, 0, -0.5, 20),
    ) as dst:
        dst.write(np.zeros((4, 4), np.uint8), 1)
    with pytest.raises(MapError, match=r"small\.tif.*4 x 4"):
        load_flood_map(SEN1_LABEL, water_path=wpath)


# --------------------------------------------------------------------------- MCDWD


def test_mcdwd_class_counts() -> None:
    _needs(MCDWD_TILE)
    m = load_flood_map(MCDWD_TILE)
    # SOURCE.md: 0: 5,014; 1: 1,946,928; 2: 329; 3: 1,304; 255: 21,086,425.
    assert m.layout == "mcdwd"
    assert m.shape == (4800, 4800)
    assert m.n_water == 1_946_928
    assert m.n_flooded == 329 + 1304
    assert int(m.nodata.sum()) == 21_086_425
    assert m.flooded.size - m.n_water - m.n_flooded - int(m.nodata.sum()) == 5014
    assert "Clarke 1866" in m.crs  # no EPSG code: kept as WKT
    lon, lat = m.to_lonlat([-0.5, 4799.5], [-0.5, 4799.5])
    np.testing.assert_allclose(lon, [-180.0, -170.0], atol=1e-6)
    np.testing.assert_allclose(lat, [60.0, 50.0], atol=1e-6)
    # ~232 m north-south; east-west shrinks with cos(55 deg).
    assert m.cell_size_m[1] == pytest.approx(231.9, abs=0.5)
    assert m.cell_size_m[0] == pytest.approx(231.9 * math.cos(math.radians(55.0)), rel=5e-3)


# --------------------------------------------------------------------------- two-mask files

UTM_TRANSFORM = (30.0, 0.0, 500000.0 - 15.0, 0.0, -30.0, 3807917.828)


def _random_masks(shape: tuple[int, int], seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    cls = rng.integers(0, 4, size=shape)  # 0 dry, 1 flooded, 2 water, 3 nodata
    return cls == 1, cls == 2, cls == 3


def test_two_mask_round_trip_projected(tmp_path: Path) -> None:
    f, w, nd = _random_masks((40, 60), seed=3)
    path = write_two_mask_geotiff(
        tmp_path / "m.tif", f, w, crs="EPSG:32611", transform=UTM_TRANSFORM, nodata=nd
    )
    m = load_flood_map(path)
    assert m.layout == "masks"
    assert m.source == str(path)
    np.testing.assert_array_equal(m.flooded, f)
    np.testing.assert_array_equal(m.water, w)
    np.testing.assert_array_equal(m.nodata, nd)
    assert m.crs == "EPSG:32611"
    assert m.transform == UTM_TRANSFORM
    assert m.cell_size_m == (30.0, 30.0)
    # Cell (0, 0) is centred on x = 500000 m, the zone 11 central meridian (117 W).
    lon, lat = m.to_lonlat(0, 0)
    assert float(lon) == pytest.approx(-117.0, abs=1e-9)
    assert 34.0 < float(lat) < 34.5


def test_lonlat_round_trip_projected(tmp_path: Path) -> None:
    f, w, _ = _random_masks((40, 60), seed=4)
    path = write_two_mask_geotiff(
        tmp_path / "m.tif", f, w, crs="EPSG:32611", transform=UTM_TRANSFORM
    )
    m = load_flood_map(path, layout="masks")
    rng = np.random.default_rng(5)
    rows, cols = rng.uniform(-0.5, 39.5, 50), rng.uniform(-0.5, 59.5, 50)
    r2, c2 = m.from_lonlat(*m.to_lonlat(rows, cols))
    np.testing.assert_allclose(r2, rows, atol=1e-6)
    np.testing.assert_allclose(c2, cols, atol=1e-6)
    # Neighbouring cell centres are one cell apart on the ground (UTM scale ~0.9997 here).
    lon, lat = m.to_lonlat([10, 10], [10, 11])
    assert _chord_m(lon[0], lat[0], lon[1], lat[1]) == pytest.approx(30.0, rel=2e-3)


def test_projected_cell_size_uses_the_linear_unit(tmp_path: Path) -> None:
    f, w, _ = _random_masks((5, 5), seed=6)
    path = write_two_mask_geotiff(
        tmp_path / "ft.tif", f, w, crs="EPSG:2227", transform=(100, 0, 6e6, 0, -100, 2e6)
    )  # California zone 3, US survey feet
    m = load_flood_map(path)
    assert m.cell_size_m == pytest.approx((30.480061, 30.480061), rel=1e-7)


def test_two_mask_short_names_nan_nodata_and_overlap(tmp_path: Path) -> None:
    path = tmp_path / "fw.tif"
    data = np.array(
        [[[1, 0, np.nan], [1, 0, 0]], [[1, 0, 0], [0, 1, np.nan]]], dtype=np.float32
    )  # band F, band W; cell (0, 0) is in both masks
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=2,
        width=3,
        count=2,
        dtype="float32",
        crs="EPSG:32611",
        transform=Affine(*UTM_TRANSFORM),
    ) as dst:
        dst.write(data)
        dst.set_band_description(1, "F")
        dst.set_band_description(2, "W")
    m = load_flood_map(path)
    assert m.layout == "masks"
    np.testing.assert_array_equal(m.nodata, [[False, False, True], [False, False, True]])
    np.testing.assert_array_equal(m.water, [[True, False, False], [False, True, False]])
    np.testing.assert_array_equal(m.flooded, [[False, False, False], [True, False, False]])


def test_map_without_flooded_cells_is_not_an_error(tmp_path: Path) -> None:
    z = np.zeros((8, 8), dtype=bool)
    path = write_two_mask_geotiff(
        tmp_path / "dry.tif", z, z, crs="EPSG:4326", transform=(0.01, 0, 10, 0, -0.01, 50)
    )
    m = load_flood_map(path)
    assert m.n_flooded == 0
    assert m.n_water == 0


# --------------------------------------------------------------------------- bad inputs


def _write_raw(path: Path, data: np.ndarray, **kw: object) -> Path:
    profile: dict[str, object] = {
        "driver": "GTiff",
        "height": data.shape[1],
        "width": data.shape[2],
        "count": data.shape[0],
        "dtype": str(data.dtype),
    }
    profile.update(kw)
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(data)
    return path


def _assert_one_line_naming(exc: pytest.ExceptionInfo[MapError], path: Path) -> None:
    msg = str(exc.value)
    assert path.name in msg
    assert "\n" not in msg


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.tif"
    with pytest.raises(MapError, match="no such file") as exc:
        load_flood_map(path)
    _assert_one_line_naming(exc, path)


def test_text_file_renamed_tif(tmp_path: Path) -> None:
    path = tmp_path / "notes.tif"
    path.write_text("this is not a raster\n")
    with pytest.raises(MapError, match="not a readable GeoTIFF") as exc:
        load_flood_map(path)
    _assert_one_line_naming(exc, path)


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_other_raster_format_is_not_a_geotiff(tmp_path: Path) -> None:
    path = tmp_path / "img.png"
    with rasterio.open(path, "w", driver="PNG", height=4, width=4, count=1, dtype="uint8") as d:
        d.write(np.zeros((1, 4, 4), np.uint8))
    with pytest.raises(MapError, match=r"not a GeoTIFF.*PNG") as exc:
        load_flood_map(path)
    _assert_one_line_naming(exc, path)


def test_wrong_bands_names_found_and_expected(tmp_path: Path) -> None:
    path = _write_raw(
        tmp_path / "three.tif",
        np.zeros((3, 4, 4), np.float32),
        crs="EPSG:4326",
        transform=Affine(0.1, 0, 0, 0, -0.1, 0),
    )
    with pytest.raises(MapError, match=r"found 3 band\(s\) of float32.*expected") as exc:
        load_flood_map(path)
    _assert_one_line_naming(exc, path)
    assert "jrc_perm_water" in str(exc.value)


def test_forced_layout_with_wrong_bands(tmp_path: Path) -> None:
    z = np.zeros((4, 4), dtype=bool)
    path = write_two_mask_geotiff(
        tmp_path / "masks.tif", z, z, crs="EPSG:4326", transform=(0.1, 0, 0, 0, -0.1, 0)
    )
    with pytest.raises(MapError, match=r"layout 'gfd' needs.*jrc_perm_water.*found 2") as exc:
        load_flood_map(path, layout="gfd")
    _assert_one_line_naming(exc, path)
    with pytest.raises(MapError, match="layout 'mcdwd' needs 1 uint8 band"):
        load_flood_map(path, layout="mcdwd")
    with pytest.raises(MapError, match="layout='bogus'"):
        load_flood_map(path, layout="bogus")  # type: ignore[arg-type]


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_no_crs_and_no_transform(tmp_path: Path) -> None:
    path = _write_raw(tmp_path / "bare.tif", np.zeros((1, 4, 4), np.int16))
    with pytest.raises(MapError, match="no CRS") as exc:
        load_flood_map(path)
    _assert_one_line_naming(exc, path)
    path2 = _write_raw(tmp_path / "nogeo.tif", np.zeros((1, 4, 4), np.int16), crs="EPSG:4326")
    with pytest.raises(MapError, match="no affine geotransform") as exc:
        load_flood_map(path2)
    _assert_one_line_naming(exc, path2)


def test_values_outside_the_layout_classes(tmp_path: Path) -> None:
    path = _write_raw(
        tmp_path / "label.tif",
        np.array([[[0, 1], [2, -1]]], np.int16),
        crs="EPSG:4326",
        transform=Affine(0.1, 0, 0, 0, -0.1, 0),
    )
    with pytest.raises(MapError, match=r"Sen1Floods11 label has values \{2\}") as exc:
        load_flood_map(path)
    _assert_one_line_naming(exc, path)


def test_ambiguous_uint8_band_needs_a_layout(tmp_path: Path) -> None:
    path = _write_raw(
        tmp_path / "mask8.tif",
        np.array([[[0, 1], [1, 0]]], np.uint8),
        crs="EPSG:4326",
        transform=Affine(0.1, 0, 0, 0, -0.1, 0),
    )
    with pytest.raises(MapError, match="ambiguous"):
        load_flood_map(path)
    assert load_flood_map(path, layout="sen1floods11").n_flooded == 2
    assert load_flood_map(path, layout="mcdwd").n_water == 2


def test_flood_map_rejects_overlapping_masks() -> None:
    ones = np.ones((2, 2), dtype=bool)
    with pytest.raises(MapError, match="disjoint"):
        FloodMap(
            flooded=ones,
            water=ones,
            nodata=~ones,
            crs="EPSG:4326",
            transform=(1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
            cell_size_m=(1.0, 1.0),
            source="",
            layout="masks",
        )
