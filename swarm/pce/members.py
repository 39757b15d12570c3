"""The outputs of an ensemble's members, kept by member index, in memory or on disk.

A database build fits every cell's expansion from all members' outputs at that
cell, so it needs all of them at once, but only a block of cells at a time. On a
small grid (the canyon: 50 x 50 cells, 20 steps) the members' outputs are a few
megabytes and stay in memory. On a whole catchment they are not: one member of
the Big Tujunga catchment (1197 x 643 cells, 40 steps, vx, vy and depth as
float64) is 740 MB, and 50 members are 37 GB. :class:`MemberStore` takes the
members as they finish (:func:`swarm.pce.ensemble.stream_ensemble`) and, past
``limit_bytes``, writes them to an HDF5 scratch file as float32 (7 significant
digits, far finer than any expansion's error), chunked by member and block of
cells and compressed with LZF (dry cells are zeros); :meth:`MemberStore.block`
reads one block of cells of every member back.

The choice is made on the first member, from its size times the members'
count. With ``keep`` the members always go to that file, and stay there
with their ``xi`` (:meth:`MemberStore.set_meta`) for a later study
(:meth:`MemberStore.open`). Either way the blocks are the same cells in the same order, so the fit
does not depend on where the members were kept, except that a stored member is
rounded to float32.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from swarm.errors import InputError

__all__ = ["BLOCK_CELLS", "DEFAULT_LIMIT_BYTES", "MEMBERS_FORMAT", "MemberStore"]

#: Value of the root ``format`` attribute of a kept members file.
MEMBERS_FORMAT = "floodswarm-members"
#: Members' outputs past this many bytes go to disk (4 GiB; ``--memory-gb``).
DEFAULT_LIMIT_BYTES = 4 << 30
#: Cells per block (and per HDF5 chunk): 16,384 cells x 40 steps x float32 = 2.6 MB.
BLOCK_CELLS = 1 << 14


class MemberStore:
    """``n`` members' named outputs of shape (T, ...) each; a context manager.

    Parameters
    ----------
    n : int
        Members, >= 1.
    limit_bytes : int
        Keep them in memory while ``n`` times one member's bytes is at most this;
        else on disk.
    scratch_dir : path, optional
        Where the scratch file goes (default: the system's temporary folder). It
        is removed by :meth:`close`.
    keep : path, optional
        Write the members to this file whatever their size, and keep it: a
        later study (another order, another reduction) reads it back with
        :meth:`open` instead of running the ensemble again.
    """

    def __init__(
        self, n: int, *, limit_bytes: int = DEFAULT_LIMIT_BYTES,
        scratch_dir: str | os.PathLike[str] | None = None,
        keep: str | os.PathLike[str] | None = None,
    ) -> None:  # fmt: skip
        if n < 1:
            raise InputError(f"members: expected n >= 1, got {n}")
        self.n = n
        self.limit_bytes = -1 if keep is not None else int(limit_bytes)
        self.scratch_dir = None if scratch_dir is None else Path(scratch_dir)
        self.keep = None if keep is None else Path(keep)
        self.shapes: dict[str, tuple[int, ...]] = {}
        self._mem: dict[str, npt.NDArray[Any]] = {}
        self._file: Any = None
        self.path: Path | None = None
        self._have = np.zeros(n, dtype=bool)
        #: named arrays that travel with the members (e.g. their ``xi``), kept in the file
        self.meta: dict[str, npt.NDArray[Any]] = {}

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> MemberStore:
        """Read back a store written with ``keep`` (read-only; :meth:`close` keeps the file)."""
        import h5py

        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise InputError(f"{path}: not a members file ({exc})") from exc
        try:
            fmt = f.attrs.get("format")
            if fmt != MEMBERS_FORMAT:
                raise InputError(f"{path}: not a members file (format {fmt!r})")
            if "complete" not in f.attrs:
                raise InputError(f"{path}: written by a build that did not finish")
            names = [k for k in f if k != "meta"]
            if not names:
                raise InputError(f"{path}: a members file without members")
            store = cls(int(f[names[0]].shape[0]), keep=path)
            store.shapes = {k: tuple(int(x) for x in f[k].attrs["shape"]) for k in names}
            store.meta = {k: np.asarray(v) for k, v in f.get("meta", {}).items()}
            store._have[:] = np.asarray(f.attrs["complete"], dtype=bool)
        except BaseException:
            f.close()
            raise
        store._file = f
        store.path = Path(path)
        return store

    def set_meta(self, **arrays: npt.ArrayLike) -> None:
        """Named arrays to keep with the members (written to a kept file on :meth:`close`)."""
        self.meta.update({k: np.asarray(v) for k, v in arrays.items()})

    # -------------------------------------------------------------- writing

    def put(self, i: int, arrays: Mapping[str, npt.NDArray[Any]]) -> None:
        """Keep member ``i``'s outputs (every member the same names and shapes)."""
        if not 0 <= i < self.n:
            raise InputError(f"member {i} outside 0..{self.n - 1}")
        if not self.shapes:
            self._allocate(arrays)
        for key, a in arrays.items():
            if key not in self.shapes or a.shape != self.shapes[key]:
                raise InputError(
                    f"member {i}: {key!r} of shape {a.shape}, expected {self.shapes.get(key)}"
                )
            if self._file is not None:
                self._file[key][i] = np.asarray(a, dtype=np.float32).reshape(a.shape[0], -1)
            else:
                self._mem[key][i] = a
        self._have[i] = True

    def _allocate(self, arrays: Mapping[str, npt.NDArray[Any]]) -> None:
        for key, a in arrays.items():
            if a.ndim < 1:
                raise InputError(f"{key!r}: a member's output needs a step axis, got a scalar")
        self.shapes = {k: tuple(a.shape) for k, a in arrays.items()}
        need = self.n * sum(int(a.nbytes) for a in arrays.values())
        if need <= self.limit_bytes:
            self._mem = {k: np.empty((self.n, *a.shape), dtype=a.dtype) for k, a in arrays.items()}
            return
        import h5py

        if self.keep is not None:
            self.path = self.keep
        else:
            fd, name = tempfile.mkstemp(
                prefix="floodswarm-members-", suffix=".h5", dir=self.scratch_dir
            )
            os.close(fd)
            self.path = Path(name)
        self._file = h5py.File(self.path, "w")
        self._file.attrs["format"] = MEMBERS_FORMAT
        for k, a in arrays.items():
            t = a.shape[0]
            cells = int(np.prod(a.shape[1:], dtype=np.int64))
            ds = self._file.create_dataset(
                k, shape=(self.n, t, cells), dtype=np.float32,
                chunks=(1, t, min(cells, BLOCK_CELLS)), compression="lzf",
            )  # fmt: skip
            ds.attrs["shape"] = a.shape

    # -------------------------------------------------------------- reading

    @property
    def on_disk(self) -> bool:
        """Whether the members went to the scratch file."""
        return self._file is not None

    @property
    def complete(self) -> bool:
        """Whether every member was put."""
        return bool(self._have.all())

    def cells(self, key: str) -> int:
        """Cells per step of output ``key`` (the product of its trailing axes)."""
        return int(np.prod(self.shapes[key][1:], dtype=np.int64))

    def block(self, key: str, a: int, b: int) -> npt.NDArray[np.float64]:
        """(n, T, b - a) float64: every member's output ``key`` at flat cells ``a:b``."""
        if not self.complete:
            missing = np.flatnonzero(~self._have)
            raise InputError(f"members {missing[:5].tolist()} not stored yet")
        if self._file is not None:
            return np.asarray(self._file[key][:, :, a:b], dtype=np.float64)
        arr = self._mem[key]
        return np.asarray(arr.reshape(self.n, arr.shape[1], -1)[:, :, a:b], dtype=np.float64)

    def blocks(self, block_cells: int = BLOCK_CELLS) -> Iterator[tuple[int, int]]:
        """The ``(a, b)`` flat cell ranges of the blocks, in order."""
        cells = self.cells(next(iter(self.shapes)))
        for a in range(0, cells, block_cells):
            yield a, min(cells, a + block_cells)

    # -------------------------------------------------------------- closing

    def close(self) -> None:
        """Drop the members; remove the scratch file."""
        f, self._file, self._mem = self._file, None, {}
        try:
            if f is not None and self.keep is not None and f.mode != "r":
                for k, v in self.meta.items():
                    f.create_dataset(f"meta/{k}", data=v)
                f.attrs["complete"] = self._have  # last: a file without it did not finish
        finally:
            try:
                if f is not None:
                    f.close()
            finally:
                if self.path is not None and self.keep is None:
                    self.path.unlink(missing_ok=True)

    def __enter__(self) -> MemberStore:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:  # fmt: skip
        self.close()
