"""swarm.pce.members: the members' outputs in memory or in a scratch (or kept) HDF5 file."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from swarm.errors import InputError
from swarm.pce.members import MemberStore

N, T, NY, NX = 5, 3, 4, 9


def _member(i: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(i)
    return {v: rng.normal(size=(T, NY, NX)) for v in ("vx", "depth")}


def _fill(store: MemberStore, order: list[int] | None = None) -> None:
    for i in order or list(range(N)):
        store.put(i, _member(i))


def test_in_memory_below_the_limit_exact() -> None:
    with MemberStore(N, limit_bytes=1 << 30) as s:
        _fill(s, [3, 0, 4, 1, 2])  # members arrive in any order
        assert not s.on_disk and s.path is None and s.complete
        blocks = list(s.blocks(10))
        assert blocks == [(0, 10), (10, 20), (20, 30), (30, 36)]
        got = np.concatenate([s.block("vx", a, b) for a, b in blocks], axis=2)
        want = np.stack([_member(i)["vx"].reshape(T, -1) for i in range(N)])
        np.testing.assert_array_equal(got, want)


def test_on_disk_past_the_limit_float32_and_removed_on_close(tmp_path: Path) -> None:
    s = MemberStore(N, limit_bytes=100, scratch_dir=tmp_path)
    _fill(s, [4, 2, 0, 1, 3])
    assert s.on_disk and s.path is not None and s.path.parent == tmp_path and s.path.exists()
    want = np.stack([_member(i)["depth"].reshape(T, -1) for i in range(N)])
    got = s.block("depth", 7, 30)
    np.testing.assert_array_equal(got, want[:, :, 7:30].astype(np.float32).astype(np.float64))
    s.close()
    assert list(tmp_path.iterdir()) == []  # the scratch file is gone


def test_a_missing_member_or_a_wrong_shape_is_refused(tmp_path: Path) -> None:
    with MemberStore(N, limit_bytes=100, scratch_dir=tmp_path) as s:
        _fill(s, [0, 1, 2, 4])
        with pytest.raises(InputError, match=r"members \[3\] not stored"):
            s.block("vx", 0, 4)
        with pytest.raises(InputError, match="shape"):
            s.put(3, {"vx": np.zeros((T, NY)), "depth": np.zeros((T, NY, NX))})
        with pytest.raises(InputError, match="outside"):
            s.put(N, _member(0))


def test_kept_members_read_back_with_their_meta(tmp_path: Path) -> None:
    path = tmp_path / "train.h5"
    xi = np.arange(N * 2, dtype=float).reshape(N, 2)
    with MemberStore(N, limit_bytes=1 << 30, keep=path) as s:  # kept: on disk whatever its size
        _fill(s)
        s.set_meta(xi=xi)
        assert s.on_disk
    assert path.exists()
    back = MemberStore.open(path)
    try:
        assert back.complete and back.n == N and back.shapes["vx"] == (T, NY, NX)
        np.testing.assert_array_equal(back.meta["xi"], xi)
        np.testing.assert_allclose(
            back.block("vx", 0, 36)[2], _member(2)["vx"].reshape(T, -1), rtol=1e-6
        )
    finally:
        back.close()
    assert path.exists()  # closing a file it read does not remove it


def test_open_refuses_what_is_not_a_members_file(tmp_path: Path) -> None:
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "floodswarm-pce"
    with pytest.raises(InputError, match="not a members file"):
        MemberStore.open(tmp_path / "other.h5")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(InputError, match="not a members file"):
        MemberStore.open(tmp_path / "junk.h5")


def _fails_at_three(x: np.ndarray) -> dict[str, np.ndarray]:
    if x[0] == 3:
        raise RuntimeError("the model failed")
    return _member(int(x[0]))


def test_a_failing_ensemble_leaves_no_scratch_file(tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    from swarm.pce.ensemble import stream_ensemble
    from swarm.pce.errors import PCEError

    params = np.arange(N, dtype=float)[:, None]
    with ThreadPoolExecutor(1) as pool, pytest.raises(PCEError, match="member 3"):
        with MemberStore(N, limit_bytes=100, scratch_dir=tmp_path) as s:
            stream_ensemble(_fails_at_three, params, s.put, executor=pool, progress=False)
    assert s.on_disk is False and list(tmp_path.iterdir()) == []


def test_an_unfinished_kept_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "train.h5"
    s = MemberStore(N, keep=path)
    s.put(0, _member(0))
    s._file.flush()  # as a killed build leaves it: members written, never closed
    with pytest.raises(InputError, match="did not finish"):
        MemberStore.open(path)
    s.close()
    back = MemberStore.open(path)  # closed: complete says which members it has
    try:
        assert not back.complete
        with pytest.raises(InputError, match="not stored"):
            back.block("vx", 0, 1)
    finally:
        back.close()
