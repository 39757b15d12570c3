"""Durable SQLite files: path checks with one-line errors, WAL with synchronous FULL."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm.durable import open_durable


class Bad(Exception):
    pass


def _fail(path: object, what: str) -> Bad:
    return Bad(f"thing {path}: {what}")


def test_opens_in_wal_with_full_sync(tmp_path: Path) -> None:
    conn = open_durable(tmp_path / "a.sqlite", _fail, "thing file", busy_timeout_s=1.0)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    conn.close()
    mem = open_durable(":memory:", _fail, "thing file", busy_timeout_s=1.0)
    mem.close()


def test_bad_paths_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(Bad, match="is a folder, not a thing file"):
        open_durable(tmp_path, _fail, "thing file", busy_timeout_s=1.0)
    with pytest.raises(Bad, match="does not exist"):
        open_durable(tmp_path / "no" / "a.sqlite", _fail, "thing file", busy_timeout_s=1.0)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all, just bytes")
    with pytest.raises(Bad, match="not an SQLite database"):
        open_durable(junk, _fail, "thing file", busy_timeout_s=1.0)
