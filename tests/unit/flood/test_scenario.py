"""Scenario files: bundled ones load, user files are validated key by key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from swarm.errors import InputError, MapError
from swarm.flood import bundled_scenarios, load_scenario

CANYON = """
name = "mine"
duration_s = 900.0
output_dt_s = 90.0
[terrain]
kind = "canyon"
nx = 20
ny = 16
[[clouds]]
x_m = 1000.0
y_m = 750.0
spread_m = 300.0
rate_mm_h = 290.0
[manning]
default = 0.03
zones = [{ rows = [0, 4], cols = [0, 20], value = 0.08 }]
[boundary]
west = "outflow"
[priors]
rain_rate = { mean = 290.0, std_rel = 0.15, unit = "mm/h" }
manning = { mean = 0.03, std = 0.0045 }
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_bundled_scenarios_load() -> None:
    assert {"canyon", "bigtujunga"} <= set(bundled_scenarios())
    c = load_scenario("canyon")
    assert c.terrain.shape == (50, 50)
    assert c.terrain.dx == pytest.approx(40.0) and c.terrain.dy == pytest.approx(30.0)
    assert c.parameter_names == ("rain_rate", "cloud_x", "cloud_y", "manning")
    stds = {p.name: p.std / p.mean for p in c.priors}
    assert all(v == pytest.approx(0.15) for v in stds.values())
    assert c.clouds[0].rate_mm_h == 290.0 and c.duration_s == 3150.0 and c.sensing_start_s == 1350.0
    b = load_scenario("bigtujunga")
    assert b.terrain.shape == (200, 200) and b.terrain.dx == pytest.approx(30.0)
    assert b.terrain.crs == "EPSG:32611"
    assert 300 < b.terrain.z.min() < b.terrain.z.max() < 1000
    full = load_scenario("bigtujunga-catchment")  # the whole tile (SOURCE.md: 315 ... 2295 m)
    assert full.terrain.shape == (643, 1197) and full.terrain.crs == "EPSG:32611"
    assert full.terrain.z.min() == 315 and full.terrain.z.max() == 2295
    assert full.duration_s == 3600.0 and full.sensing_start_s == 1800.0
    # its mountain slopes need the Froude limit; the canyon and the crop run without one
    assert full.froude_max == 1.0 and full.setup().froude_max == 1.0
    assert c.froude_max == 0.0 and b.froude_max == 0.0


def test_user_file_with_zones_and_parameters(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, CANYON))
    assert sc.name == "mine" and sc.terrain.shape == (16, 20)
    assert sc.manning[0, 0] == 0.08 and sc.manning[10, 10] == 0.03
    setup = sc.setup({"rain_rate": 200.0, "manning": 0.05})
    assert setup.clouds[0].rate_mm_h == 200.0
    n = np.asarray(setup.manning)
    assert n[10, 10] == 0.05 and n[0, 0] == 0.08  # zones keep their own value
    with pytest.raises(InputError, match="unknown parameter 'wind'"):
        sc.setup({"wind": 3.0})


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('name = "mine"', 'name = "mine"\ncolour = "red"', "unknown key.*colour"),
        ("rate_mm_h = 290.0", "rate_mm_h = -1.0", "rate_mm_h must be >= 0"),
        ("default = 0.03", "default = 0.0", "manning.default must be > 0"),
        ("nx = 20", "nx = 2", "at least 3x3"),
        ("spread_m = 300.0", "spread_m = 300.0\nheight = 3", r"clouds\[0\].*unknown key"),
        ('west = "outflow"', 'west = "sink"', "boundary.west"),
        ('kind = "canyon"', 'kind = "moon"', "terrain.kind"),
        ("std_rel = 0.15", "std_rel = 0.0", "std must be > 0"),
        ("rain_rate = {", "wind = {", "priors.wind: unknown parameter"),
        ("value = 0.08", "value = -0.08", "value must be > 0"),
        ('name = "mine"', 'name = "mine"\nfroude_max = -1', "froude_max must be >= 0"),
        ('name = "mine"', 'name = "mine"\nfroude_max = "yes"', "froude_max must be a number"),
    ],
)
def test_bad_scenarios_name_the_problem(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in CANYON
    with pytest.raises(InputError, match=message):
        load_scenario(_write(tmp_path, CANYON.replace(old, new, 1)))


def test_every_parameter_has_its_units() -> None:
    from swarm.flood.scenario import PARAMETER_UNITS, PARAMETERS

    assert set(PARAMETER_UNITS) == set(PARAMETERS)
    for name, (unit, _, accepted) in PARAMETER_UNITS.items():
        assert accepted[unit] == 1.0, name  # the model's own unit is accepted as it is
    for name in bundled_scenarios():  # the bundled files use the model's units
        for prior in load_scenario(name).priors:
            assert prior.unit == PARAMETER_UNITS[prior.name][0]


@pytest.mark.parametrize(
    ("unit", "mean", "std", "stored"),
    [
        ('"mm/h"', 290.0, 43.5, "mm/h"),
        ('"mm  h^-1"', 290.0, 43.5, "mm/h"),  # runs of spaces count as one
        ('"m/s"', 290.0 / 3.6e6, 43.5 / 3.6e6, "mm/h"),  # converted: the model reads mm/h
        ('"in/h"', 290.0 / 25.4, 43.5 / 25.4, "mm/h"),
        (None, 290.0, 43.5, "mm/h"),  # no unit: the model's
    ],
)
def test_prior_units_are_converted_to_the_models(
    tmp_path: Path, unit: str | None, mean: float, std: float, stored: str
) -> None:
    spec = f"mean = {mean!r}, std = {std!r}" + (f", unit = {unit}" if unit else "")
    text = CANYON.replace('rain_rate = { mean = 290.0, std_rel = 0.15, unit = "mm/h" }',
                          f"rain_rate = {{ {spec} }}")  # fmt: skip
    text = text.replace("manning = { mean = 0.03, std = 0.0045 }",
                        'manning = { mean = 0.03, std = 0.0045, unit = "s/m^(1/3)" }')  # fmt: skip
    rain, manning = load_scenario(_write(tmp_path, text)).priors
    assert (rain.mean, rain.std, rain.unit) == (pytest.approx(290.0), pytest.approx(43.5), stored)
    assert (manning.mean, manning.unit) == (0.03, "s m^-1/3")
    km = text.replace("[priors]", '[priors]\ncloud_x = { mean = 1.0, std = 0.15, unit = "km" }')
    cloud_x = load_scenario(_write(tmp_path, km)).priors[0]
    assert (cloud_x.mean, cloud_x.std, cloud_x.unit) == (1000.0, 150.0, "m")


@pytest.mark.parametrize(
    ("prior", "message"),
    [
        ('rain_rate = { mean = 1.0, std = 0.1, unit = "furlongs/fortnight" }',
         "priors.rain_rate.unit: 'furlongs/fortnight' is not a rain rate for rain_rate; "
         "accepted: mm/h, mm h^-1, mm h-1, mm/hr, cm/h, in/h, mm/s, m/s, m s^-1 (converted to mm/h)"),
        ('manning = { mean = 0.03, std = 0.01, unit = "m" }',
         "priors.manning.unit: 'm' is not a Manning coefficient for manning; accepted: "
         "s m^-1/3, s m^(-1/3), s/m^(1/3), s/m^1/3 (converted to s m^-1/3)"),
        ('cloud_x = { mean = 1000.0, std = 100.0, unit = "mm/h" }',
         "priors.cloud_x.unit: 'mm/h' is not a length for cloud_x; accepted: m, km"),
        ('cloud_y = { mean = 750.0, std = 100.0, unit = "M" }', "'M' is not a length"),
        ('spread = { mean = 300.0, std = 30.0, unit = 3 }', "priors.spread.unit must be a string"),
    ],
)  # fmt: skip
def test_a_wrong_unit_is_one_line_naming_the_parameter(
    tmp_path: Path, prior: str, message: str
) -> None:
    text = CANYON.split("[priors]")[0] + f"[priors]\n{prior}\n"
    with pytest.raises(InputError) as info:
        load_scenario(_write(tmp_path, text))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_unknown_scenario_and_broken_toml(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown scenario 'nowhere'"):
        load_scenario("nowhere")
    with pytest.raises(InputError, match="cannot read scenario"):
        load_scenario(_write(tmp_path, "name = [unclosed"))


def test_dem_with_holes_is_refused(tmp_path: Path) -> None:
    dem = tmp_path / "dem.tif"
    z = np.full((20, 20), 100.0, dtype=np.float32)
    z[5, 5] = -9999.0
    with rasterio.open(
        dem, "w", driver="GTiff", width=20, height=20, count=1, dtype="float32",
        crs="EPSG:32611", transform=from_origin(400000, 3800000, 30, 30), nodata=-9999.0,
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    text = CANYON.replace('kind = "canyon"\nnx = 20\nny = 16', 'kind = "dem"\npath = "dem.tif"')
    with pytest.raises(MapError, match="no-data holes"):
        load_scenario(_write(tmp_path, text))
    # a window that avoids the hole works
    ok = text.replace('path = "dem.tif"', 'path = "dem.tif"\nwindow = [8, 20, 0, 20]')
    sc = load_scenario(_write(tmp_path, ok, "ok.toml"))
    assert sc.terrain.shape == (12, 20)


def test_dem_cropped_to_a_lonlat_bbox_and_a_geographic_dem_warped(tmp_path: Path) -> None:
    # a geographic DEM (1 arc-second, near Los Angeles): the scenario warps it onto UTM 11 N
    d = 1.0 / 3600.0
    z = np.add.outer(np.arange(30.0), np.arange(40.0)).astype(np.float32) + 100.0
    with rasterio.open(
        tmp_path / "geo.tif", "w", driver="GTiff", width=40, height=30, count=1,
        dtype="float32", crs="EPSG:4326", transform=from_origin(-118.3, 34.2, d, d),
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    text = CANYON.replace('kind = "canyon"\nnx = 20\nny = 16', 'kind = "dem"\npath = "geo.tif"')
    sc = load_scenario(_write(tmp_path, text))
    assert sc.terrain.crs == "EPSG:32611" and sc.manning.shape == sc.terrain.shape
    assert 25.0 < sc.terrain.dx < 31.0
    box = f"bbox = [{-118.3 + 5 * d}, {34.2 - 25 * d}, {-118.3 + 35 * d}, {34.2 - 5 * d}]"
    cropped = load_scenario(
        _write(tmp_path, text.replace('path = "geo.tif"', f'path = "geo.tif"\n{box}'), "b.toml")
    )
    assert (
        cropped.terrain.shape[0] < sc.terrain.shape[0]
        and cropped.terrain.shape[1] < sc.terrain.shape[1]
    )
    both = text.replace('path = "geo.tif"', f'path = "geo.tif"\n{box}\nwindow = [0, 10, 0, 10]')
    with pytest.raises(InputError, match=r"window .* or bbox .*, not both"):
        load_scenario(_write(tmp_path, both, "c.toml"))
    bad = text.replace('path = "geo.tif"', 'path = "geo.tif"\nbbox = [-118.2, 34.1, -118.3, 34.2]')
    with pytest.raises(
        InputError, match=r"terrain\.bbox: west -118\.2 must be less than east -118\.3"
    ):
        load_scenario(_write(tmp_path, bad, "d.toml"))
