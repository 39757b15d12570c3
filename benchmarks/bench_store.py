"""Store benchmark: durable inserts per second of the ground store and the agent outbox.

Cases (each on a fresh file in ``--dir``, WAL, ``synchronous=FULL``):

``store 1/txn``
    :meth:`ground_station.store.SQLiteStore.add_measurement`, one measurement
    per transaction: what the ground station does when it acknowledges each
    measurement as it arrives (one fsync each).
``store batch B``
    :meth:`~ground_station.store.SQLiteStore.add_many` of ``B`` measurements
    per transaction (the ground acknowledging a burst at once).
``outbox 1/txn`` and ``outbox batch B``
    :meth:`agents.outbox.Outbox.put` / ``put_many`` of the same payloads.
``sqlite3 floor 1/txn``
    A bare ``INSERT`` of the payload into a two-column table, one per
    transaction with the same pragmas: the cost of the commit (fsync) alone,
    to show what the store's own work adds.

Messages are built and encoded before the clock starts; the encoded bytes are
passed to the store as the received payload, as the ground station does. Each
case runs ``--repeat`` times; reported: the median rate (inserts per second)
and microseconds per insert, and the slowest and fastest repeat. One insert per
transaction is bound by the disk's fsync latency; batching amortises it.

Run: ``python benchmarks/bench_store.py [--n N] [--repeat R] [--dir DIR] [--json]``.
Put ``--dir`` on the disk the ground station will use: on a tmpfs fsync is free
and the figures mean nothing.
"""

from __future__ import annotations

import argparse
import json
import platform
import sqlite3
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.outbox import Outbox
from ground_station.store import SQLiteStore
from swarm.messages import Measurement, encode

MISSION = "bench"
T0 = 1_700_000_000.0

#: A case: inserts into a fresh file, returns (rows found, seconds of the inserts alone).
Case = Callable[[Path], tuple[int, float]]


def measurements(n: int) -> list[tuple[Measurement, bytes]]:
    """``n`` distinct measurements with their encoded bytes."""
    out = []
    for i in range(n):
        m = Measurement(
            src="uav-1",
            seq=i,
            time=T0 + i,
            mission=MISSION,
            measurement_id=f"uav-1-m{i}",
            drop_id=f"uav-1-d{i // 10}",
            drifter_id=f"d{i // 10}",
            agent="uav-1",
            step=i // 10,
            cell=(i % 500, i // 500),
            x_m=float(i),
            y_m=-float(i),
            velocity=(0.3, -0.1),
            error_bound=(0.05, 0.05),
            measured_at=T0 + i,
        )
        out.append((m, encode(m)))
    return out


def _batches(seq: list[Any], size: int) -> list[list[Any]]:
    return [seq[i : i + size] for i in range(0, len(seq), size)]


def case_store(msgs: list[tuple[Measurement, bytes]], batch: int) -> Case:
    def run(path: Path) -> tuple[int, float]:
        with SQLiteStore(path, MISSION) as s:
            t0 = time.perf_counter()
            if batch == 1:
                for m, p in msgs:
                    s.add_measurement(m, p)
            else:
                for chunk in _batches(msgs, batch):
                    s.add_many(chunk)
            dt = time.perf_counter() - t0
            return s.counts().measurements, dt

    return run


def case_outbox(msgs: list[tuple[Measurement, bytes]], batch: int) -> Case:
    items = [(m.measurement_id, "measurement", p) for m, p in msgs]

    def run(path: Path) -> tuple[int, float]:
        with Outbox(path, owner="uav-1") as b:
            t0 = time.perf_counter()
            if batch == 1:
                for i, k, p in items:
                    b.put(i, k, p)
            else:
                for chunk in _batches(items, batch):
                    b.put_many(chunk)
            dt = time.perf_counter() - t0
            return b.depth(), dt

    return run


def case_floor(msgs: list[tuple[Measurement, bytes]]) -> Case:
    def run(path: Path) -> tuple[int, float]:
        conn = sqlite3.connect(path, isolation_level=None)
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute("CREATE TABLE t (id TEXT PRIMARY KEY, payload BLOB)")
            t0 = time.perf_counter()
            for m, p in msgs:
                conn.execute("BEGIN IMMEDIATE")
                conn.execute("INSERT INTO t VALUES (?, ?)", (m.measurement_id, p))
                conn.execute("COMMIT")
            dt = time.perf_counter() - t0
            return int(conn.execute("SELECT COUNT(*) FROM t").fetchone()[0]), dt
        finally:
            conn.close()

    return run


def time_case(fn: Case, n: int, repeat: int, folder: Path) -> dict[str, Any]:
    """Run ``fn`` on ``repeat`` fresh files; rates in inserts per second.

    Opening (schema creation) and closing are outside the timed part.
    """
    rates = []
    for r in range(repeat):
        path = folder / f"bench-{time.monotonic_ns()}-{r}.sqlite"
        got, dt = fn(path)
        if got != n:
            raise AssertionError(f"{n} inserted, {got} found")
        rates.append(n / dt)
        for suffix in ("", "-wal", "-shm"):
            Path(f"{path}{suffix}").unlink(missing_ok=True)
    med = statistics.median(rates)
    return {
        "median_per_s": med,
        "us_per_insert": 1e6 / med,
        "min_per_s": min(rates),
        "max_per_s": max(rates),
        "repeats": repeat,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300, help="measurements per repeat")
    ap.add_argument("--repeat", type=int, default=5, help="repeats per case (median)")
    ap.add_argument("--batch", type=int, nargs="+", default=[10, 100], help="batch sizes")
    ap.add_argument("--dir", type=Path, default=None, help="folder of the files (default: temp)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n: expected >= 1")
    if args.repeat < 1:
        ap.error("--repeat: expected >= 1")
    if any(b < 1 for b in args.batch):
        ap.error("--batch: expected sizes >= 1")
    if args.dir is not None and not args.dir.is_dir():
        ap.error(f"--dir: {args.dir} is not a folder")
    msgs = measurements(args.n)
    cases: list[tuple[str, Case]] = [
        ("sqlite3 floor 1/txn", case_floor(msgs)),
        ("store 1/txn", case_store(msgs, 1)),
        *[(f"store batch {b}", case_store(msgs, b)) for b in args.batch],
        ("outbox 1/txn", case_outbox(msgs, 1)),
        *[(f"outbox batch {b}", case_outbox(msgs, b)) for b in args.batch],
    ]
    with tempfile.TemporaryDirectory(dir=args.dir, prefix="bench-store-") as tmp:
        folder = Path(tmp)
        results = [
            {"case": name, **time_case(fn, args.n, args.repeat, folder)} for name, fn in cases
        ]
    meta = {
        "python": platform.python_version(),
        "sqlite": sqlite3.sqlite_version,
        "machine": platform.machine(),
        "dir": str(args.dir or Path(tempfile.gettempdir())),
        "n": args.n,
        "payload_bytes": len(msgs[0][1]),
    }
    if args.json:
        json.dump({"meta": meta, "results": results}, sys.stdout, indent=2)
        print()
        return 0
    print(
        f"{args.n} measurements of {meta['payload_bytes']} B per repeat, median of "
        f"{args.repeat}; files in {meta['dir']}; SQLite {meta['sqlite']}, WAL, synchronous=FULL"
    )
    print(f"{'case':<22} {'inserts/s':>10} {'us/insert':>10} {'min/s':>9} {'max/s':>9}")
    print("-" * 64)
    for r in results:
        print(
            f"{r['case']:<22} {r['median_per_s']:>10.0f} {r['us_per_insert']:>10.1f} "
            f"{r['min_per_s']:>9.0f} {r['max_per_s']:>9.0f}"
        )
    one = next(r for r in results if r["case"] == "store 1/txn")["median_per_s"]
    best = max((r for r in results if r["case"].startswith("store batch")), default=None,
               key=lambda r: r["median_per_s"])  # fmt: skip
    if best is not None:
        print(f"{best['case']}: {best['median_per_s'] / one:.1f}x the rate of one per transaction")
    return 0


if __name__ == "__main__":
    sys.exit(main())
