"""Tests of the HDF5 coefficient database (:mod:`swarm.pce.database`)."""

from __future__ import annotations

import dataclasses
import os
import random
from pathlib import Path

import h5py
import numpy as np
import pytest

import swarm
from swarm.errors import InputError
from swarm.pce import (
    CoefficientDatabase,
    DatabaseError,
    GridInfo,
    HoldoutError,
    Prior,
    assemble_chunks,
    database_bytes_chunks,
    file_sha256,
    fit_pce,
    h5hash,
    holdout_error,
    multi_indices,
    read_coefficient_step,
    read_database,
    sample_priors,
    verify_database,
    write_database,
)
from swarm.pce import database as dbmod

PRIORS = (
    Prior("manning_n", 0.035, 0.015, "s m^-1/3"),
    Prior("rain_rate", 20.0, 8.0, "mm h^-1"),
)
T, NY, NX = 3, 4, 5
GRID = GridInfo(ny=NY, nx=NX, dx_m=10.0, dy_m=-10.0, crs="EPSG:32617", origin=(500000.0, 3.8e6))


def _db() -> CoefficientDatabase:
    rng = np.random.default_rng(0)
    p1 = 3  # k = 2, order 1
    coef = {v: rng.normal(size=(p1, T, NY, NX)) for v in ("vx", "vy", "depth")}
    return CoefficientDatabase(
        grid=GRID,
        times_s=np.array([0.0, 600.0, 1200.0]),
        priors=PRIORS,
        order=1,
        indices=multi_indices(2, 1),
        coef=coef,
        members=40,
        holdout={
            "vx": HoldoutError(0.02, np.array([np.nan, 0.01, 0.03]), 0.005, np.array([0.0, 1, 2])),
            "vy": HoldoutError(0.04, np.array([0.1, 0.02, 0.03])),
        },
        created="2026-05-01T12:00:00+00:00",
        error_maps={"vx": np.abs(rng.normal(size=(T, NY, NX)))},
    )


@pytest.fixture
def written(tmp_path: Path) -> tuple[Path, CoefficientDatabase, str]:
    db = _db()
    path = tmp_path / "coef.h5"
    digest = write_database(path, db)
    return path, db, digest


def _assert_same(a: CoefficientDatabase, b: CoefficientDatabase) -> None:
    assert a.grid == b.grid
    np.testing.assert_array_equal(a.times_s, b.times_s)
    assert a.priors == b.priors
    assert a.order == b.order and a.members == b.members
    np.testing.assert_array_equal(a.indices, b.indices)
    assert a.variables == b.variables
    for v in a.coef:
        assert a.coef[v].dtype == b.coef[v].dtype == np.float32
        np.testing.assert_array_equal(a.coef[v], b.coef[v])
    assert a.holdout.keys() == b.holdout.keys()
    for v, ha in a.holdout.items():
        hb = b.holdout[v]
        assert ha.overall == hb.overall and ha.masked_overall == hb.masked_overall
        np.testing.assert_array_equal(ha.per_step, hb.per_step)
        if ha.masked_per_step is None:
            assert hb.masked_per_step is None
        else:
            np.testing.assert_array_equal(ha.masked_per_step, hb.masked_per_step)
    assert a.created == b.created and a.software_version == b.software_version
    assert a.error_maps.keys() == b.error_maps.keys()
    for v, e in a.error_maps.items():
        assert b.error_maps[v].dtype == np.float32
        np.testing.assert_array_equal(e, b.error_maps[v])


def test_round_trip_all_fields(written: tuple[Path, CoefficientDatabase, str]) -> None:
    path, db, digest = written
    back = read_database(path)
    _assert_same(db, back)
    assert back.software_version == swarm.__version__
    assert back.content_sha256 == digest and len(digest) == 64
    assert verify_database(path) == digest
    assert back.holdout["vx"].masked_overall == 0.005 and "depth" not in back.holdout
    assert [p.name for p in os.scandir(path.parent)] == ["coef.h5"]  # no temp file left


def test_content_hash_is_deterministic(tmp_path: Path) -> None:
    assert write_database(tmp_path / "a.h5", _db()) == write_database(tmp_path / "b.h5", _db())


def test_data_hash_is_the_numbers_without_the_creation_time(tmp_path: Path) -> None:
    replace = dataclasses.replace
    a = write_database(tmp_path / "a.h5", _db())
    b = write_database(tmp_path / "b.h5", replace(_db(), created="2027-01-01T00:00:00+00:00"))
    assert a != b  # the content hash covers when it was made
    da, db_ = (dbmod.database_data_sha256(tmp_path / n) for n in ("a.h5", "b.h5"))
    assert da == db_ and len(da) == 64 and da != a
    assert read_database(tmp_path / "a.h5").data_sha256 == da
    coef = dict(_db().coef)
    coef["vx"] = coef["vx"] + 1e-3  # other numbers: another data hash
    write_database(tmp_path / "c.h5", replace(_db(), coef=coef))
    assert dbmod.database_data_sha256(tmp_path / "c.h5") != da


def test_a_data_hash_that_does_not_match_is_refused(
    written: tuple[Path, CoefficientDatabase, str],
) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:  # a consistent content hash over a wrong data hash
        f.attrs["data_sha256"] = "0" * 64
        del f.attrs["content_sha256"]
    with h5py.File(path, "r+") as f:
        f.attrs["content_sha256"] = h5hash.load(f, str(path)).digest
    with pytest.raises(DatabaseError, match="data hash mismatch"):
        read_database(path)


def test_one_step_is_one_compressed_chunk(written: tuple[Path, CoefficientDatabase, str]) -> None:
    path, db, _ = written
    with h5py.File(path, "r") as f:
        d = f["pce/vx/coef"]
        assert d.dtype == np.float32 and d.shape == (3, T, NY, NX)
        assert d.chunks == (3, 1, NY, NX)
        assert d.compression == "gzip" and d.shuffle and d.fletcher32
        assert d.id.get_num_chunks() == T
        offsets = {d.id.get_chunk_info(i).chunk_offset for i in range(T)}
        assert offsets == {(0, t, 0, 0) for t in range(T)}
        assert f.attrs["schema_version"] == 1
    for t in range(T):
        np.testing.assert_array_equal(read_coefficient_step(path, "vy", t), db.coef["vy"][:, t])
    with pytest.raises(InputError, match="step"):
        read_coefficient_step(path, "vy", T)


def _flip_byte_in_chunk(path: Path, var: str, step: int) -> None:
    with h5py.File(path, "r") as f:
        info = f[f"pce/{var}/coef"].id.get_chunk_info(step)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(1)
        fh.seek(-1, os.SEEK_CUR)
        fh.write(bytes([b[0] ^ 0xFF]))


def test_flipped_byte_in_coefficients_is_detected(
    written: tuple[Path, CoefficientDatabase, str],
) -> None:
    path, db, _ = written
    _flip_byte_in_chunk(path, "vx", 1)
    for verify in (True, False):
        with pytest.raises(DatabaseError, match="/pce/vx/coef"):
            read_database(path, verify=verify)
    with pytest.raises(DatabaseError, match="step 1"):
        read_coefficient_step(path, "vx", 1)
    np.testing.assert_array_equal(read_coefficient_step(path, "vx", 0), db.coef["vx"][:, 0])


def test_rewritten_value_is_a_hash_mismatch(
    written: tuple[Path, CoefficientDatabase, str],
) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:
        f["pce/vy/coef"][0, 2, 1, 1] += 1.0  # valid HDF5, checksums recomputed
    with pytest.raises(DatabaseError, match="content hash mismatch"):
        read_database(path)
    read_database(path, verify=False)  # structurally fine: only the hash catches it


@pytest.mark.parametrize(
    ("obj", "name", "value"),
    [
        ("grid", "dx_m", 10.5),
        ("params", "stds", np.array([0.015, 8.5])),
        ("/", "members", 41),
        ("pce/vx", "holdout_rel_error", 0.0),
        ("/", "extra", "x"),
    ],
)
def test_tampered_attribute_is_a_hash_mismatch(
    written: tuple[Path, CoefficientDatabase, str], obj: str, name: str, value: object
) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:
        f[obj].attrs[name] = value
    with pytest.raises(DatabaseError, match="content hash mismatch"):
        read_database(path)


def test_wrong_schema_version(written: tuple[Path, CoefficientDatabase, str]) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 2
    with pytest.raises(DatabaseError, match="schema version 2; this reader supports 1"):
        read_database(path)
    with pytest.raises(DatabaseError, match="schema version"):
        read_coefficient_step(path, "vx", 0)


def test_missing_dataset(written: tuple[Path, CoefficientDatabase, str]) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:
        del f["times_s"]
    with pytest.raises(DatabaseError, match="missing dataset /times_s"):
        read_database(path, verify=False)
    with pytest.raises(DatabaseError):
        read_database(path)


def test_missing_required_variable(written: tuple[Path, CoefficientDatabase, str]) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:
        del f["pce/vy"]
    with pytest.raises(DatabaseError, match="missing group /pce/vy"):
        read_database(path, verify=False)


def test_not_hdf5_or_missing(tmp_path: Path) -> None:
    bad = tmp_path / "coef.h5"
    bad.write_bytes(b"this is not HDF5\n" * 100)
    with pytest.raises(DatabaseError, match="not an HDF5 file"):
        read_database(bad)
    with pytest.raises(DatabaseError, match="no such file"):
        read_database(tmp_path / "absent.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(DatabaseError, match="not a coefficient database"):
        read_database(other)


def test_failed_write_keeps_old_file(
    written: tuple[Path, CoefficientDatabase, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path, _, digest = written
    before = path.read_bytes()

    def boom(f: h5py.File, db: CoefficientDatabase) -> None:
        f.attrs["format"] = "half"
        raise RuntimeError("disk full")

    monkeypatch.setattr(dbmod, "_write", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_database(path, _db())
    assert path.read_bytes() == before and verify_database(path) == digest
    assert [p.name for p in os.scandir(path.parent)] == ["coef.h5"]


def test_chunks_split_and_assemble(
    written: tuple[Path, CoefficientDatabase, str], tmp_path: Path
) -> None:
    path, db, digest = written
    raw = path.read_bytes()
    sha = file_sha256(path)
    pieces = list(database_bytes_chunks(path, 1000))
    assert [i for i, _ in pieces] == list(range(len(pieces)))
    assert len(pieces) == -(-len(raw) // 1000) and all(len(b) == 1000 for _, b in pieces[:-1])
    shuffled = [*pieces, pieces[2]]  # out of order, one retransmission
    random.Random(0).shuffle(shuffled)
    out = tmp_path / "received.h5"
    assert assemble_chunks(shuffled, sha.upper(), out_path=out) == raw
    back = read_database(out)
    assert back.content_sha256 == digest
    _assert_same(db, back)


def test_corrupted_or_missing_chunk_detected(
    written: tuple[Path, CoefficientDatabase, str],
) -> None:
    path, _, _ = written
    sha = file_sha256(path)
    pieces = list(database_bytes_chunks(path, 512))
    i, b = pieces[3]
    bad = [*pieces[:3], (i, b[:10] + bytes([b[10] ^ 1]) + b[11:]), *pieces[4:]]
    with pytest.raises(DatabaseError, match="file hash mismatch"):
        assemble_chunks(bad, sha)
    with pytest.raises(DatabaseError, match=r"missing chunks \[3\]"):
        assemble_chunks(pieces[:3] + pieces[4:], sha)
    with pytest.raises(DatabaseError, match="twice"):
        assemble_chunks([*pieces, (i, b"x")], sha)
    with pytest.raises(DatabaseError, match="file hash mismatch"):
        assemble_chunks(pieces[:-1], sha)  # truncated: the tail is gone
    with pytest.raises(InputError, match="chunk_size"):
        list(database_bytes_chunks(path, 0))


def test_database_validation() -> None:
    db = _db()
    with pytest.raises(InputError, match="missing required variables"):
        CoefficientDatabase(
            grid=GRID, times_s=db.times_s, priors=PRIORS, order=1, indices=db.indices,
            coef={"vx": db.coef["vx"]}, members=40,
        )  # fmt: skip
    with pytest.raises(InputError, match=r"coef\['vy'\]: expected shape"):
        CoefficientDatabase(
            grid=GRID, times_s=db.times_s, priors=PRIORS, order=1, indices=db.indices,
            coef={"vx": db.coef["vx"], "vy": db.coef["vy"][:, :2]}, members=40,
        )  # fmt: skip
    with pytest.raises(InputError, match="members"):
        CoefficientDatabase(
            grid=GRID, times_s=db.times_s, priors=PRIORS, order=1, indices=db.indices,
            coef=db.coef, members=2,
        )  # fmt: skip
    with pytest.raises(InputError, match="dx_m"):
        GridInfo(ny=2, nx=2, dx_m=0.0, dy_m=1.0, crs="", origin=(0.0, 0.0))


def test_from_fitted_expansions(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    c = rng.normal(size=(2, T, NY, NX))
    params, xi = sample_priors(PRIORS, 12, seed=0)
    outputs = {v: s * np.einsum("nk,k...->n...", params, c) for v, s in (("vx", 1.0), ("vy", -2.0))}
    pces = {v: fit_pce(xi[:8], y[:8], 1, transform=PRIORS) for v, y in outputs.items()}
    hold = {v: holdout_error(pces[v], xi[8:], y[8:]) for v, y in outputs.items()}
    db = CoefficientDatabase.from_pces(GRID, [0.0, 60.0, 120.0], pces, members=8, holdout=hold)
    path = tmp_path / "fit.h5"
    write_database(path, db)
    back = read_database(path)
    v0, lc = back.pce("vy").linear_coefficients()
    np.testing.assert_allclose(lc, -2.0 * c, rtol=1e-5, atol=1e-5)  # float32 storage
    np.testing.assert_allclose(v0, 0.0, atol=1e-4)
    assert back.holdout["vx"].overall < 1e-6


def test_error_maps_are_validated() -> None:
    db = _db()
    kw = {f: getattr(db, f) for f in ("grid", "times_s", "priors", "order", "indices", "coef",
                                       "members")}  # fmt: skip
    with pytest.raises(InputError, match="error_maps"):
        CoefficientDatabase(**kw, error_maps={"vx": np.zeros((T, NY))})
    with pytest.raises(InputError, match="error_maps"):
        CoefficientDatabase(**kw, error_maps={"vx": -np.ones((T, NY, NX))})


# ----------------------------------------------------------------------------- CF description


def test_netcdf_readers_see_the_grid(written: tuple[Path, CoefficientDatabase, str]) -> None:
    """xarray (h5netcdf) finds the dimensions and coordinates; GDAL the CRS and transform."""
    import rasterio
    import xarray as xr
    from rasterio.transform import Affine

    path, db, _ = written
    with xr.open_dataset(path, engine="h5netcdf") as root:
        assert root.attrs["Conventions"] == "CF-1.8"
        assert dict(root.sizes) == {"step": T, "y": NY, "x": NX}
        np.testing.assert_array_equal(root["x"].values, 500000.0 + 10.0 * (np.arange(NX) + 0.5))
        np.testing.assert_array_equal(root["y"].values, 3.8e6 - 10.0 * (np.arange(NY) + 0.5))
        assert root["x"].attrs["standard_name"] == "projection_x_coordinate"
        assert root["y"].attrs["units"] == "metre"
        assert root["times_s"].dims == ("step",)
        assert root["crs"].attrs["grid_mapping_name"] == "transverse_mercator"
    with xr.open_dataset(path, engine="h5netcdf", group="pce/vx") as vx:
        assert vx["coef"].dims == ("term", "step", "y", "x")
        assert vx["coef"].attrs["grid_mapping"] == "/crs"
        assert vx["coef"].attrs["units"] == "m s-1"
        assert vx["holdout_rms_error"].dims == ("step", "y", "x")
        np.testing.assert_array_equal(vx["coef"].values, db.coef["vx"])
    with xr.open_dataset(path, engine="h5netcdf", group="pce") as pce:
        assert pce["indices"].dims == ("term", "parameter")
    with rasterio.open(f"netcdf:{path}:/pce/vx/holdout_rms_error") as r:
        assert r.crs.to_epsg() == 32617
        assert r.transform == Affine(10.0, 0.0, 500000.0, 0.0, -10.0, 3.8e6)
        np.testing.assert_array_equal(r.read(), db.error_maps["vx"])


def test_scale_attachments_are_in_the_content_hash(
    written: tuple[Path, CoefficientDatabase, str],
) -> None:
    path, _, _ = written
    with h5py.File(path, "r+") as f:
        d = f["pce/vy/coef"]
        d.dims[3].detach_scale(f["x"])  # valid HDF5, every value unchanged
    with pytest.raises(DatabaseError, match="content hash mismatch"):
        read_database(path)


def test_a_file_without_the_cf_description_still_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A database written before the CF description: same contents, its own hash verifies."""
    monkeypatch.setattr(dbmod, "_write_cf", lambda f, db: None)
    path = tmp_path / "old.h5"
    digest = write_database(path, _db())
    with h5py.File(path, "r") as f:
        assert "x" not in f and "Conventions" not in f.attrs
    back = read_database(path)
    assert back.content_sha256 == digest
    _assert_same(_db(), back)


def test_grid_without_crs_has_no_grid_mapping(tmp_path: Path) -> None:
    db = _db()
    local = GridInfo(ny=NY, nx=NX, dx_m=10.0, dy_m=10.0, crs="", origin=(0.0, 0.0))
    path = tmp_path / "local.h5"
    write_database(path, dataclasses.replace(db, grid=local))
    with h5py.File(path, "r") as f:
        assert "crs" not in f and "grid_mapping" not in f["pce/vx/coef"].attrs
        assert f["x"].attrs["units"] == "m"
    assert read_database(path).grid == local
