"""Tests of the agent's store-and-forward queue (:mod:`agents.outbox`).

Idempotent puts, insertion order, backoff and due times, acks (unknown and
repeated ones counted), durability across a real ``SIGKILL`` of a writing
process, threads, bad paths, and exactly-once arrival at the ground store over
a lossy link with restarts of both sides.
"""

from __future__ import annotations

import os
import random
import selectors
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from agents.outbox import (
    APPLICATION_ID,
    SCHEMA_VERSION,
    Outbox,
    OutboxError,
    OutboxFileError,
)
from ground_station.store import SQLiteStore
from swarm.errors import InputError
from swarm.messages import Ack, Measurement, decode, encode

REPO = Path(__file__).resolve().parents[3]
T0 = 1_700_000_000.0


@pytest.fixture
def path(tmp_path: Path) -> Path:
    return tmp_path / "outbox.sqlite"


@pytest.fixture
def box(path: Path) -> Any:
    b = Outbox(path, base_delay_s=1.0, max_delay_s=8.0, clock=lambda: T0)
    yield b
    b.close()


def ids(items: list[Any]) -> list[str]:
    return [i.msg_id for i in items]


# ----------------------------------------------------------------------------- put / pending


def test_put_is_idempotent_and_keeps_the_first_payload(box: Outbox) -> None:
    assert box.put("m1", "measurement", b"one") is True
    assert box.put("m1", "measurement", b"two") is False
    assert box.put("m1", "drop", b"three") is True  # the key is (kind, id)
    assert box.depth() == 2
    [first, second] = box.pending()
    assert (first.kind, first.msg_id, first.payload) == ("measurement", "m1", b"one")
    assert (second.kind, second.payload) == ("drop", b"three")
    s = box.stats()
    assert (s.put_new, s.put_duplicate, s.depth) == (2, 1, 2)


def test_pending_is_in_insertion_order(box: Outbox) -> None:
    order = [f"e{i}" for i in (5, 2, 9, 1, 7)]
    for n, i in enumerate(order):
        box.put(i, "measurement", bytes([n]))
    assert ids(box.pending()) == order
    assert ids(box.pending(limit=2)) == order[:2]
    assert box.pending(limit=0) == []
    seqs = [i.seq for i in box.pending()]
    assert seqs == sorted(seqs)
    assert all(i.put_at == T0 and i.attempts == 0 and i.next_at is None for i in box.pending())


def test_put_many_is_one_call(box: Outbox) -> None:
    assert box.put_many([("a", "drop", b"1"), ("b", "drop", b"2"), ("a", "drop", b"3")]) == [
        True,
        True,
        False,
    ]
    assert ids(box.pending()) == ["a", "b"]


@pytest.mark.parametrize(
    ("msg_id", "kind", "payload", "match"),
    [
        ("", "drop", b"x", "msg_id"),
        ("a" * 257, "drop", b"x", "msg_id"),
        ("a", "", b"x", "kind"),
        ("a", "drop", "text", "payload"),
        (3, "drop", b"x", "msg_id"),
    ],
)
def test_put_rejects_bad_input(
    box: Outbox, msg_id: Any, kind: Any, payload: Any, match: str
) -> None:
    with pytest.raises(InputError, match=match):
        box.put(msg_id, kind, payload)
    assert box.depth() == 0


# ----------------------------------------------------------------------------- retries


def test_backoff_doubles_up_to_the_cap(box: Outbox) -> None:
    box.put("m", "measurement", b"x")
    waits = []
    t = T0
    for _ in range(6):
        assert box.mark_sent(["m"], t) == 1
        [item] = box.pending()
        waits.append(item.next_at - t)  # type: ignore[operator]
        assert item.last_sent_at == t
        t = item.next_at  # type: ignore[assignment]
    assert waits == [1.0, 2.0, 4.0, 8.0, 8.0, 8.0]
    assert box.pending()[0].attempts == 6
    assert [box.backoff_s(n) for n in (0, 1, 2, 3, 4, 2000)] == [0.0, 1.0, 2.0, 4.0, 8.0, 8.0]


def test_due_follows_the_retry_times(box: Outbox) -> None:
    for i in range(3):
        box.put(f"m{i}", "measurement", b"x")
    assert ids(box.due(T0)) == ["m0", "m1", "m2"]  # never sent: due
    assert box.next_due_at() == float("-inf")
    box.mark_sent(["m0", "m1"], T0)
    assert ids(box.due(T0)) == ["m2"]
    box.mark_sent(["m2"], T0 + 0.5)
    assert box.next_due_at() == T0 + 1.0
    assert ids(box.due(T0 + 1.0)) == ["m0", "m1"]
    assert ids(box.due(T0 + 1.5)) == ["m0", "m1", "m2"]
    assert ids(box.due(T0 + 1.5, limit=1)) == ["m0"]
    box.mark_sent(["m0"], T0 + 1.0)  # second send: next in 2 s
    assert ids(box.due(T0 + 2.9)) == ["m1", "m2"]
    assert ids(box.due(T0 + 3.0)) == ["m0", "m1", "m2"]


def test_a_clock_that_went_back_does_not_stall_the_queue(box: Outbox) -> None:
    box.put("m", "measurement", b"x")
    box.mark_sent(["m"], T0 + 3600)  # sent under a clock that was an hour fast
    assert ids(box.due(T0)) == ["m"]  # next_at > now + max_delay_s: due


def test_retry_now_makes_every_pending_event_due(box: Outbox) -> None:
    for i in range(4):
        box.put(f"m{i}", "measurement", b"x")
    box.mark_sent([f"m{i}" for i in range(4)], T0)
    box.ack(["m3"])
    assert box.due(T0) == []
    assert box.retry_now() == 3
    assert ids(box.due(T0)) == ["m0", "m1", "m2"]
    assert box.pending()[0].attempts == 1  # the count stays for the next backoff


def test_jitter_shortens_waits_within_its_bound(path: Path) -> None:
    with Outbox(path, base_delay_s=2.0, max_delay_s=2.0, jitter=0.5, rng=random.Random(3)) as b:
        b.put_many([(f"m{i}", "drop", b"x") for i in range(50)])
        b.mark_sent([f"m{i}" for i in range(50)], T0)
        waits = [i.next_at - T0 for i in b.pending()]  # type: ignore[operator]
    assert all(1.0 <= w <= 2.0 for w in waits)
    assert max(waits) - min(waits) > 0.5  # actually spread


def test_mark_sent_skips_unknown_acked_and_other_kinds(box: Outbox) -> None:
    box.put("a", "drop", b"x")
    box.put("a", "measurement", b"y")
    box.put("b", "drop", b"z")
    box.ack(["b"], kind="drop")
    assert box.mark_sent(["a", "b", "zz"], T0, kind="measurement") == 1
    assert [(i.kind, i.attempts) for i in box.pending()] == [("drop", 0), ("measurement", 1)]


@pytest.mark.parametrize(
    "kw",
    [
        {"base_delay_s": 0.0},
        {"base_delay_s": float("nan")},
        {"base_delay_s": 5.0, "max_delay_s": 1.0},
        {"jitter": 1.0},
        {"jitter": -0.1},
        {"owner": "a/b" * 100},
    ],
)
def test_bad_settings(path: Path, kw: dict[str, Any]) -> None:
    with pytest.raises(InputError):
        Outbox(path, **kw)


def test_non_finite_times_are_refused(box: Outbox) -> None:
    box.put("m", "drop", b"x")
    with pytest.raises(InputError, match="at"):
        box.mark_sent(["m"], float("inf"))
    with pytest.raises(InputError, match="now"):
        box.due(float("nan"))


# ----------------------------------------------------------------------------- acks


def test_ack_removes_and_counts_unknown_and_repeats(box: Outbox) -> None:
    for i in range(5):
        box.put(f"m{i}", "measurement", b"payload")
    assert box.ack(["m1", "m3", "ghost"], kind="measurement") == 2
    assert ids(box.pending()) == ["m0", "m2", "m4"]
    assert box.ack(["m1", "m0"]) == 1  # m1 again: a repeat
    s = box.stats()
    assert (s.depth, s.acked, s.acks, s.repeat_acks, s.unknown_acks) == (2, 3, 3, 1, 1)
    assert box.depth() == 2


def test_ack_keeps_a_tombstone_so_put_stays_idempotent(box: Outbox, path: Path) -> None:
    box.put("m1", "measurement", b"x" * 1000)
    box.ack(["m1"])
    assert box.put("m1", "measurement", b"x" * 1000) is False  # a replayed log
    assert box.depth() == 0
    with sqlite3.connect(path) as conn:
        assert conn.execute("SELECT length(payload), acked_at FROM outbox").fetchone() == (0, T0)
    assert box.purge_acked(T0 + 1) == 1
    assert box.put("m1", "measurement", b"x") is True  # purged: may be queued again


def test_ack_of_another_kind_leaves_the_event(box: Outbox) -> None:
    box.put("x1", "drop", b"d")
    box.put("x1", "measurement", b"m")
    assert box.ack(["x1"], kind="drop") == 1
    assert [(i.kind, i.msg_id) for i in box.pending()] == [("measurement", "x1")]


def test_large_id_lists_are_chunked(box: Outbox) -> None:
    box.put_many([(f"m{i}", "measurement", b"x") for i in range(1200)])
    assert box.mark_sent([f"m{i}" for i in range(1200)], T0) == 1200
    assert box.ack([f"m{i}" for i in range(0, 1200, 2)]) == 600
    assert box.depth() == 600


# ----------------------------------------------------------------------------- file


def test_durability_settings(box: Outbox) -> None:
    p = box.pragmas()
    assert p["journal_mode"] == "wal"
    assert p["synchronous"] == 2  # FULL
    assert p["application_id"] == APPLICATION_ID


def test_queue_survives_close_and_reopen(path: Path) -> None:
    with Outbox(path, owner="uav-1") as b:
        for i in range(6):
            b.put(f"m{i}", "measurement", bytes([i]))
        b.mark_sent(["m0", "m1"], T0)
        b.ack(["m2"])
    with Outbox(path, owner="uav-1") as b:  # the restarted agent
        assert ids(b.pending()) == ["m0", "m1", "m3", "m4", "m5"]
        assert [i.payload for i in b.pending()] == [bytes([i]) for i in (0, 1, 3, 4, 5)]
        assert b.pending()[0].attempts == 1 and b.pending()[0].next_at == T0 + 1.0
        assert b.put("m2", "measurement", b"\x02") is False
        assert b.owner == "uav-1"


def test_owner_is_recorded_and_checked(path: Path) -> None:
    Outbox(path, owner="uav-1").close()
    with Outbox(path) as b:
        assert b.owner == "uav-1"
    with pytest.raises(OutboxFileError, match="belongs to agent uav-1, not uav-2") as e:
        Outbox(path, owner="uav-2")
    assert str(path) in str(e.value)


def test_use_after_close(path: Path) -> None:
    b = Outbox(path)
    b.close()
    b.close()
    with pytest.raises(OutboxError, match="after close"):
        b.put("m", "drop", b"x")
    with pytest.raises(OutboxError, match="after close"):
        b.depth()


def _one_line_naming(e: pytest.ExceptionInfo[OutboxFileError], p: Path) -> None:
    assert isinstance(e.value, InputError)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_missing_folder(tmp_path: Path) -> None:
    p = tmp_path / "none" / "q.sqlite"
    with pytest.raises(OutboxFileError, match="does not exist") as e:
        Outbox(p)
    _one_line_naming(e, p)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_folder_not_writable(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    try:
        with pytest.raises(OutboxFileError, match="not writable") as e:
            Outbox(ro / "q.sqlite")
        _one_line_naming(e, ro / "q.sqlite")
    finally:
        ro.chmod(0o700)


@pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="needs Linux sysfs")
def test_folder_that_refuses_files_even_to_root() -> None:
    p = Path("/sys/kernel/floodswarm-outbox-test.sqlite")
    with pytest.raises(OutboxFileError) as e:
        Outbox(p)
    _one_line_naming(e, p)


def test_not_sqlite_and_not_an_outbox(tmp_path: Path) -> None:
    text = tmp_path / "t.sqlite"
    text.write_bytes(b"\x00garbage that is no database at all" * 4)
    with pytest.raises(OutboxFileError, match="not an SQLite database") as e:
        Outbox(text)
    _one_line_naming(e, text)
    store = tmp_path / "store.sqlite"
    SQLiteStore(store, "m1").close()
    with pytest.raises(OutboxFileError, match="not a floodswarm outbox") as e:
        Outbox(store)
    _one_line_naming(e, store)


def test_another_schema_version_is_refused(path: Path) -> None:
    Outbox(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute("INSERT INTO schema_version VALUES (?, 0)", (SCHEMA_VERSION + 1,))
    with pytest.raises(OutboxFileError, match=rf"schema version {SCHEMA_VERSION + 1} is newer"):
        Outbox(path)


# ----------------------------------------------------------------------------- threads


def test_threads_put_and_ack_concurrently(path: Path) -> None:
    n_threads, per_thread = 4, 80
    new: dict[int, list[str]] = {}
    barrier = threading.Barrier(n_threads + 1)
    with Outbox(path) as b:

        def producer(t: int) -> None:
            barrier.wait()
            mine = []
            for i in range(per_thread):
                key = f"m{t * per_thread // 2 + i}"  # overlapping ranges
                if b.put(key, "measurement", key.encode()):
                    mine.append(key)
            new[t] = mine

        threads = [threading.Thread(target=producer, args=(t,)) for t in range(n_threads)]
        for th in threads:
            th.start()
        barrier.wait()
        acked = 0
        while any(th.is_alive() for th in threads):  # an acker races the producers
            acked += b.ack([i.msg_id for i in b.pending(limit=20)])
        for th in threads:
            th.join(timeout=60)
        acked += b.ack([i.msg_id for i in b.pending()])
        all_new = [k for v in new.values() for k in v]
        expected = {f"m{i}" for i in range((n_threads - 1) * per_thread // 2 + per_thread)}
        assert sorted(all_new) == sorted(expected)  # each key new exactly once
        assert acked == len(expected) and b.depth() == 0
        assert b.stats().acked == len(expected)


# ----------------------------------------------------------------------------- crash safety

_PRODUCER = textwrap.dedent(
    """
    import sys
    from agents.outbox import Outbox

    box = Outbox(sys.argv[1], owner="uav-1")
    print("ready", flush=True)
    i = 0
    while True:
        box.put(f"uav-1-m{i}", "measurement", f"payload-{i}".encode() * 20)
        print(i, flush=True)  # put() returned: the agent may now publish it
        i += 1
    """
)


def _read_lines(proc: subprocess.Popen[str], n: int, timeout_s: float = 60.0) -> list[str]:
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    lines: list[str] = []
    try:
        while len(lines) < n:
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(left):
                raise AssertionError(f"child gave {len(lines)} of {n} lines in {timeout_s} s")
            line = proc.stdout.readline()
            if not line:
                err = proc.stderr.read() if proc.stderr else ""
                raise AssertionError(f"child exited early: {err[-2000:]}")
            lines.append(line.strip())
    finally:
        sel.close()
    return lines


def test_sigkill_mid_put_keeps_every_returned_put(path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", _PRODUCER, str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        start_new_session=True,
    )
    try:
        assert _read_lines(proc, 1) == ["ready"]
        returned = [int(x) for x in _read_lines(proc, 50)]
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        raw_ids = [r[0] for r in conn.execute("SELECT msg_id FROM outbox")]
    assert len(raw_ids) == len(set(raw_ids))  # none duplicated
    with Outbox(path, owner="uav-1") as b:  # the agent restarted with the same id
        items = b.pending()
    got = ids(items)
    assert got[: len(returned)] == [f"uav-1-m{i}" for i in returned]
    assert len(returned) <= len(got) <= len(returned) + 1  # at most the put in flight
    assert got == [f"uav-1-m{i}" for i in range(len(got))]
    assert all(it.payload == f"payload-{i}".encode() * 20 for i, it in enumerate(items))


# ----------------------------------------------------------------------------- end to end


def _measurement(i: int) -> Measurement:
    return Measurement(
        src="uav-1",
        seq=i,
        time=T0 + i,
        mission="m1",
        measurement_id=f"uav-1-m{i}",
        drop_id="uav-1-d0",
        drifter_id="d0",
        agent="uav-1",
        step=i,
        cell=(i, 0),
        x_m=float(i),
        y_m=0.0,
        velocity=(0.1, 0.2),
        error_bound=(0.05, 0.05),
        measured_at=T0 + i,
    )


def test_store_and_forward_over_a_lossy_link_arrives_exactly_once(tmp_path: Path) -> None:
    """Agent outbox -> lossy link -> ground store -> lossy acks, with restarts of both."""
    rng = random.Random(7)
    qpath, spath = tmp_path / "uav-1.sqlite", tmp_path / "ground.sqlite"
    box = Outbox(qpath, owner="uav-1", base_delay_s=1.0, max_delay_s=4.0)
    store = SQLiteStore(spath, "m1")
    n, now, delivered = 60, T0, 0
    outage = (T0 + 10, T0 + 25)  # nothing gets through in this window
    for step in range(400):
        now += 0.5
        if step < n:  # one new measurement per tick
            m = _measurement(step)
            box.put(m.measurement_id, "measurement", encode(m), at=now)
        if step in (30, 80):  # kill-and-restart both sides (close = the process ends)
            box.close()
            store.close()
            box = Outbox(qpath, owner="uav-1", base_delay_s=1.0, max_delay_s=4.0)
            store = SQLiteStore(spath, "m1")
        due = box.due(now, limit=16)
        box.mark_sent(ids(due), now)
        up = not outage[0] <= now < outage[1]
        acked = []
        for item in due:
            if up and rng.random() > 0.3:  # 30 % of the sends are lost
                msg = decode(item.payload, Measurement)
                store.add_measurement(msg, item.payload)  # durable, then acked
                delivered += 1
                acked.append(msg.measurement_id)
        if acked and up and rng.random() > 0.3:  # and 30 % of the acks
            ack = Ack(src="ground", seq=step, time=now, mission="m1", agent="uav-1",
                      kind="measurement", ids=tuple(acked))  # fmt: skip
            box.ack(decode(encode(ack), Ack).ids, kind=ack.kind)
        if step >= n and box.depth() == 0:
            break
    assert box.depth() == 0, f"still queued: {box.depth()}"
    rows = store.measurements("m1")
    assert sorted(r.message.measurement_id for r in rows) == sorted(f"uav-1-m{i}" for i in range(n))
    assert all(r.message == _measurement(int(r.message.step)) for r in rows)
    c = store.counts()
    assert c.measurements == n and c.conflicts == 0
    assert delivered > n  # retries did happen, the store took each once
    box.close()
    store.close()
