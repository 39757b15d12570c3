"""``swarm ground export``: what the mission learned, as files that GIS and hydrology tools open.

Reads the ground's mission store (``DATA/ground.sqlite`` of ``swarm ground --data-dir
DATA``; ``swarm sim --out OUT`` leaves it in ``OUT/ground``) and the PCE database the
estimate was made on (its grid, CRS and step times), and writes into ``--out``:

- ``<mission>-estimate-v<N>.nc``: the estimate (the latest, or ``--version N``) as
  NetCDF-4, CF-1.8 (:func:`swarm.export.estimate_dataset`): depth, velocity and speed
  with their standard deviations, the flooded mask, the parameter estimate;
- ``<mission>-estimate-v<N>-<field>.tif``: one Cloud-Optimised GeoTIFF per field, a
  band per time step (band descriptions name the step and its UTC time), each checked
  with rio-cogeo's ``cog_validate``;
- ``<mission>-points.gpkg``: a GeoPackage with the layers ``drops`` and
  ``measurements``, points in WGS84 (EPSG:4326) with UTC times
  (:func:`swarm.export.drop_points`, :func:`swarm.export.measurement_points`).

The valid time of a step is ``--start`` (the UTC time of the flood run's time 0) plus
the step's model time; without ``--start`` the drops date it
(:func:`swarm.export.start_from_drops`). A store with drops and measurements but no
estimate gives the GeoPackage alone.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import InputError, SwarmError

__all__ = ["STORE_FILE", "ExportError", "add_arguments", "export", "parse_start", "run"]

#: The store's file name in the ground's data folder (``swarm ground --data-dir``).
STORE_FILE = "ground.sqlite"


class ExportError(SwarmError):
    """A file did not come out as it must (a COG that does not validate): exit code 1.

    Bad input (no store, an unknown version, the wrong database) is an
    :class:`~swarm.errors.InputError` instead, raised before anything is written.
    """

    exit_code = 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm ground export``."""
    p.add_argument(
        "--store", default="ground-data", metavar="PATH",
        help=f"the ground's store: its {STORE_FILE}, or the data folder holding it "
        "(swarm ground --data-dir; swarm sim --out OUT leaves OUT/ground)",
    )  # fmt: skip
    p.add_argument(
        "--database", default=None, metavar="FILE",
        help="the PCE database the estimate was made on (default: the one the estimate "
        "names, found beside the store, in its summary.json or the folder above)",
    )  # fmt: skip
    p.add_argument("--mission", default=None, help="mission id (default: the store's only one)")
    p.add_argument(
        "--version", type=int, default=None, metavar="N", help="estimate version (default: latest)"
    )
    p.add_argument(
        "--start", default=None, metavar="TIME",
        help="UTC time of the flood run's time 0, ISO 8601 (2026-05-01T12:00:00Z) or unix s "
        "(default: dated from the earliest drop)",
    )  # fmt: skip
    p.add_argument("--out", default="export", metavar="DIR", help="output folder (created)")
    p.add_argument("--json", action="store_true", help="print the paths written as one JSON object")


def parse_start(text: str) -> float:
    """``--start`` as unix seconds: ISO 8601 (a time without a zone is UTC) or a number."""
    try:
        return float(text)
    except ValueError:
        pass
    try:
        t = dt.datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        raise InputError(
            f"--start {text!r}: expected ISO 8601 (2026-05-01T12:00:00Z) or unix seconds"
        ) from None
    return (t if t.tzinfo else t.replace(tzinfo=dt.UTC)).timestamp()


def _store_path(path: Path) -> Path:
    p = path / STORE_FILE if path.is_dir() else path
    if not p.exists():
        raise InputError(
            f"--store {path}: no mission store there (a ground writes DATA/{STORE_FILE}; "
            "swarm sim --out OUT leaves it in OUT/ground)"
        )
    return p


def _mission(store: Path, given: str | None) -> str:
    from ground_station.store import store_missions

    missions = store_missions(store)
    if given is not None:
        if given not in missions:
            raise InputError(f"--mission {given}: the store {store} holds {', '.join(missions)}")
        return given
    if len(missions) != 1:
        raise InputError(f"store {store} holds missions {', '.join(missions)}: give --mission")
    return missions[0]


def _candidates(store: Path) -> list[Path]:
    """Databases a ground may have used: its summary's, then the .h5 files beside it and above."""
    found: list[Path] = []
    summary = store.parent / "summary.json"
    if summary.is_file():
        try:
            named = json.loads(summary.read_text(encoding="utf-8")).get("database")
        except (OSError, ValueError, AttributeError):
            named = None
        if isinstance(named, str):
            found += [Path(named), store.parent / named]
    for folder in (store.parent, store.parent.parent):
        found += sorted(folder.glob("*.h5"))
    out: list[Path] = []
    for p in found:
        if p.is_file() and p.resolve() not in {q.resolve() for q in out}:
            out.append(p)
    return out


def _database(store: Path, given: str | None, sha: str | None) -> Path:
    """The database: ``--database`` (checked against the estimate's), or the one it names."""
    from swarm.pce.database import file_sha256

    if given is not None:
        p = Path(given)
        if not p.is_file():
            raise InputError(f"--database {given}: no such file")
        if sha is not None and file_sha256(p) != sha:
            raise InputError(
                f"--database {given}: not the database the estimate was made on "
                f"(its sha256 is {sha[:16]}...)"
            )
        return p
    candidates = _candidates(store)
    if sha is None:
        if len(candidates) == 1:
            return candidates[0]
        raise InputError(f"store {store}: no estimate names its database: give --database")
    for p in candidates:
        if file_sha256(p) == sha:
            return p
    raise InputError(
        f"store {store}: the estimate's database (sha256 {sha[:16]}...) is not beside it: "
        "give --database"
    )


def write_netcdf(ds: Any, path: Path) -> None:
    """The dataset as NetCDF-4 (h5netcdf), fields compressed, coordinates without fill values."""
    enc: dict[str, dict[str, Any]] = {}
    for name in ds.data_vars:
        enc[str(name)] = {"zlib": True, "complevel": 4} if ds[name].ndim >= 2 else {}
        if ds[name].dtype.kind != "f":
            enc[str(name)]["_FillValue"] = None
    for name in ds.coords:
        if ds[name].dtype.kind in "fiu":
            enc[str(name)] = {"_FillValue": None}
    enc["time"] = {"_FillValue": None, "dtype": "float64", **ds["time"].encoding}
    ds.to_netcdf(path, engine="h5netcdf", format="NETCDF4", encoding=enc)


def write_cog(ds: Any, name: str, path: Path, grid: Any) -> None:
    """One field of the dataset as a Cloud-Optimised GeoTIFF on ``grid`` (its CRS and
    transform), a band per step named by its step and UTC time; validated."""
    import rasterio
    from rasterio.io import MemoryFile
    from rio_cogeo.cogeo import cog_translate, cog_validate
    from rio_cogeo.profiles import cog_profiles

    from swarm.export import iso_utc
    from swarm.pce.cf import affine

    da = ds[name]
    data = np.asarray(da.values)
    t, ny, nx = data.shape
    profile = {"driver": "GTiff", "width": nx, "height": ny, "count": t, "dtype": data.dtype.name,
               "crs": grid.crs, "transform": rasterio.Affine(*affine(grid)),
               "nodata": float("nan") if data.dtype.kind == "f" else None,
               # bands are steps, never colours: 3 or 4 byte bands would default to RGB(A),
               # and an alpha band would mask the others
               "photometric": "MINISBLACK"}  # fmt: skip
    unix_ms = ds["time"].values.astype("datetime64[ms]").astype(np.int64)
    tags = {k: str(v) for k, v in da.attrs.items() if k in ("long_name", "units", "standard_name")}
    with MemoryFile() as mem:
        with mem.open(**profile) as tmp:
            tmp.write(data)
            tmp.update_tags(**tags, mission=ds.attrs["mission"],
                            estimate_version=ds.attrs["estimate_version"])  # fmt: skip
            for i, (step, ms) in enumerate(zip(ds["step"].values, unix_ms, strict=True), start=1):
                when = iso_utc(ms / 1000.0)
                tmp.set_band_description(i, f"{name} step {int(step)} {when}")
                tmp.update_tags(i, step=int(step), time=when)
        with mem.open() as src:
            cog = {**cog_profiles.get("deflate"), "photometric": "MINISBLACK"}
            cog_translate(src, path, cog, quiet=True,
                          forward_band_tags=True, in_memory=True)  # fmt: skip
    valid, errors, _warnings = cog_validate(path, quiet=True)
    if not valid:
        raise ExportError(f"{path}: not a valid COG ({'; '.join(errors)})")


def write_geopackage(layers: list[Any], path: Path) -> None:
    """Point layers (:class:`swarm.export.Points`) into one GeoPackage, WGS84, UTC times."""
    import struct

    from pyogrio.raw import write

    path.unlink(missing_ok=True)
    for layer in layers:
        wkb = np.array(
            [struct.pack("<BIdd", 1, 1, x, y) for x, y in zip(layer.lon, layer.lat, strict=True)],
            dtype=object,
        )
        names = list(layer.columns)
        write(
            str(path), wkb, [layer.columns[n] for n in names], names, layer=layer.name,
            driver="GPKG", geometry_type="Point", crs="EPSG:4326", append=path.exists(),
            gdal_tz_offsets={"time": np.full(len(layer), 100)},  # GDAL's "UTC" time-zone flag
        )  # fmt: skip


def export(
    store: str | os.PathLike[str], out: str | os.PathLike[str], *, database: str | None = None,
    mission: str | None = None, version: int | None = None, start: float | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Write the store's estimate and events into ``out`` (module docstring); what was written.

    Raises
    ------
    InputError
        No store, an empty one, an unknown mission or version, a database that is not
        the estimate's, a grid without a CRS.
    """
    from ground_station.store import SQLiteStore
    from swarm.export import (
        drop_points,
        estimate_dataset,
        iso_utc,
        measurement_points,
        start_from_drops,
    )
    from swarm.pce.reduced import read_any_database

    path = _store_path(Path(store))
    m = _mission(path, mission)
    st = SQLiteStore(path, m)
    try:
        counts = st.counts()
        if counts.drops + counts.measurements + counts.estimates == 0:
            raise InputError(f"store {path}: mission {m} has no drops, measurements or estimates")
        est = st.latest_estimate(m) if version is None else st.estimate(m, version)
        if version is not None and est is None:
            latest = st.latest_estimate(m)
            have = f"the latest is v{latest.version}" if latest else "it has none"
            raise InputError(f"--version {version}: the store has no such estimate ({have})")
        drops = [s.message for s in st.drops(m)]
        measurements = [s.message for s in st.measurements(m)]
    finally:
        st.close()
    db_path = _database(path, database, None if est is None else est.database_sha256)
    db = read_any_database(db_path)  # the dense one, or the reduced one the agents had
    if not db.grid.crs.strip():
        raise InputError(f"database {db_path}: its grid has no CRS: nothing to georeference")
    # everything in memory first: bad input is refused before a file is written
    ds, how = None, "given (--start)"
    if est is not None:
        if start is None:
            if not drops:
                raise InputError(f"store {path}: no drop dates the estimate's steps: give --start")
            start = start_from_drops(drops, db.times_s)
            how = "dated from the earliest drop: its time less its step's model time"
        ds = estimate_dataset(est, db, start, time_comment=f"flood run's time 0 {how}")
    points = [drop_points(drops, db.grid), measurement_points(measurements, db.grid)]
    dest = Path(out)
    dest.mkdir(parents=True, exist_ok=True)
    written: dict[str, Any] = {"mission": m, "store": str(path), "database": str(db_path),
                               "estimate_version": None, "netcdf": None, "cogs": {}}  # fmt: skip
    if est is not None and ds is not None and start is not None:
        stem = f"{m}-estimate-v{est.version}"
        write_netcdf(ds, dest / f"{stem}.nc")
        cogs = {}
        for name in ds.data_vars:
            if ds[name].dims == ("time", "y", "x"):
                cogs[str(name)] = str(dest / f"{stem}-{name}.tif")
                write_cog(ds, str(name), Path(cogs[str(name)]), db.grid)
        written.update(estimate_version=est.version, flood_start=iso_utc(start),
                       netcdf=str(dest / f"{stem}.nc"), cogs=cogs)  # fmt: skip
    gpkg = dest / f"{m}-points.gpkg"
    write_geopackage(points, gpkg)
    written.update(geopackage=str(gpkg), drops=len(drops), measurements=len(measurements))
    return written


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``swarm ground export``: :func:`export` of the flags; prints what it wrote."""
    start = None if args.start is None else parse_start(args.start)
    out = export(args.store, args.out, database=args.database, mission=args.mission,
                 version=args.version, start=start)  # fmt: skip
    if not args.json:
        if out["netcdf"]:
            print(f"estimate v{out['estimate_version']} (flood start {out['flood_start']}):")
            print(f"  {out['netcdf']}")
            for p in out["cogs"].values():
                print(f"  {p}")
        else:
            print("no estimate in the store: points only")
        print(f"{out['drops']} drops, {out['measurements']} measurements: {out['geopackage']}")
    return out
