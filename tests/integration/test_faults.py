"""Fault tests: the swarm's real processes (``swarm ground``, ``swarm agent``) over real Zenoh.

1. **Relay around a cut link**, in network namespaces (``netns.py``): hosts
   G (ground), A (``uav1``) and B (``uav2``), links G-A, G-B and A-B, no
   forwarding. G-A is cut with an nftables drop rule on A for
   :data:`CUT_S` seconds mid-mission. A keeps getting estimates and acks
   through B, its drops and measurements reach G through B, and A's
   direct link comes back after the restore. Skipped without root, ``ip``
   or ``nft``.
2. **Crashes**, on loopback: an agent killed with SIGKILL while it has
   unacknowledged events, restarted on its data folder; the ground station
   stopped with SIGTERM and restarted on its data folder and port. Two
   tests pin a product bug these runs found and that is now fixed
   (:data:`RESTART_BUG`: a node now draws a new Zenoh id on every start).
3. **Malformed payloads** on every key the processes subscribe to, from a
   plain Zenoh session, while a mission runs.
4. **A frozen ground**: the ground station stopped with SIGSTOP for two
   leases across a step, then resumed. Zenoh leaves one agent's router
   without the ground's declarations in most such runs (docs/zenoh-bugs.md);
   the agents' uplink watchdog re-opens that agent's session, and every
   agent's queued events are stored within :data:`RECOVER_S` of the SIGCONT.

What is observed from outside, without changes to the product: every
process's log (``SWARM_LOG=INFO``: one line per step flown) and its
``--json`` summary; the ground's SQLite store after it exited (one row per
id, ``received_at``, ``conflicts``); the agents' outboxes after a kill; and an
observer process, a plain Zenoh client that prints every ``AgentState``
(``link``, ``estimate_version``, ``queue_depth``, ``plan_step``) and every
estimate version that reaches the router it is connected to.

Run as a script, this module is that observer (``python -m
tests.integration.test_faults observe ENDPOINT MISSION``), or the publisher
of the restart test (``publish ENDPOINT MISSION RUN``).

Faults are scheduled at mission times (the epoch is known), the only waits
that are not on an event; every other wait is on a log line, a summary or
an observed message, with a generous timeout (2 shared cores).
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from swarm.bus.keys import (
    ack_key,
    agents_selector,
    database_key,
    drop_key,
    estimate_announce_key,
    estimate_key,
    measurement_key,
    plan_key,
    state_key,
)
from swarm.messages import (
    Ack,
    AgentState,
    DatabaseAnnounce,
    DecodeStats,
    DropEvent,
    EstimateAnnounce,
    FloodEstimate,
    Measurement,
    Message,
    PlanIntent,
    decode,
    encode,
)
from tests.integration.netns import Netns, unavailable

ROOT = Path(__file__).resolve().parents[2]
PY = [sys.executable, "-m", "swarm.cli"]
MISSION = "faults"
TIME_SCALE = 45.0  # a 90 s planning step takes 2 s of wall time
STEP_S = 90.0 / TIME_SCALE
DB_STEPS = 35  # steps of the canyon database (52.5 min)
STARTS = {"uav1": "27,12", "uav2": "27,30", "uav3": "20,22"}
STARTUP_S = 10.0  # from launching the agents to step 0 (2 shared cores, numba imports)
WAIT_S = 60.0  # upper bound of any wait on an event
#: How long the G-A link is cut: 20 s, ten planning steps (the relay takes over after one
#: lease, about 1 s).
CUT_S = 20.0

pytestmark = pytest.mark.slow


# ----------------------------------------------------------------------------- processes


class Proc:
    """One ``swarm`` process: its stdout (summary) and stderr (log) go to files."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        logs: Path,
        *,
        spawn: Callable[..., subprocess.Popen[Any]] | None = None,
    ) -> None:
        self.name = name
        self.out = logs / f"{name}.out"
        self.log = logs / f"{name}.log"
        env = {**os.environ, "SWARM_LOG": "INFO", "PYTHONUNBUFFERED": "1"}
        with self.out.open("wb") as out, self.log.open("wb") as err:
            if spawn is None:
                self.proc: subprocess.Popen[Any] = subprocess.Popen(
                    list(argv), stdout=out, stderr=err, env=env, cwd=ROOT,
                    start_new_session=True,
                )  # fmt: skip
            else:
                self.proc = spawn(list(argv), stdout=out, stderr=err, env=env, cwd=ROOT)

    def text(self) -> str:
        return self.out.read_text(errors="replace") if self.out.exists() else ""

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def tail(self, n: int = 25) -> str:
        return f"--- {self.name} (exit {self.proc.poll()}):\n" + "\n".join(
            self.log_text().splitlines()[-n:] + self.text().splitlines()[-3:]
        )

    def wait_for(self, pred: Callable[[], bool], what: str, timeout: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if self.proc.poll() is not None and not pred():
                raise AssertionError(f"{self.name} exited before {what}\n{self.tail()}")
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"{self.name}: no {what} within {timeout:.0f} s\n{self.tail()}"
                )
            time.sleep(0.05)

    def wait_ready(self) -> None:
        self.wait_for(lambda: "ready" in self.text(), "ready line")

    def wait_step(self, step: int) -> None:
        self.wait_for(lambda: step in self.steps_flown(), f"step {step}")

    def steps_flown(self) -> list[int]:
        """Steps this process logged as flown (its drifter dropped), in order."""
        out = []
        for line in self.log_text().splitlines():
            if ": step " in line and "agents.agent" in line and ", dropped " in line:
                out.append(int(line.split(": step ", 1)[1].split(",", 1)[0]))
        return out

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)

    def exit(self, timeout: float = WAIT_S) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{self.name} did not exit in {timeout:.0f} s\n{self.tail()}"
            ) from None

    def stop(self) -> dict[str, Any]:
        """SIGTERM, wait, the summary (asserts a clean exit)."""
        self.signal(signal.SIGTERM)
        rc = self.exit()
        assert rc == 0, self.tail()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        for line in reversed(self.text().splitlines()):
            if line.startswith("{"):
                out: dict[str, Any] = json.loads(line)
                return out
        raise AssertionError(f"{self.name} printed no summary\n{self.tail()}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass


class Mission:
    """Command lines of one mission's processes, and every process started (killed at the end)."""

    def __init__(
        self, tmp: Path, database: Path, steps: int, spawn: Any = None, *, secure: bool = False
    ) -> None:
        self.tmp = tmp
        #: with secure, mission keys: every process on tls/ endpoints with its bus settings
        self.keys: Path | None = None
        if secure:
            from swarm.security import init_keys

            self.keys = tmp / "keys"
            init_keys(self.keys, MISSION, {"ground": "ground", "world": "world", "obs": "monitor",
                                           **dict.fromkeys(STARTS, "agent")})  # fmt: skip
        self.database = database
        self.steps = steps
        self.first_step = DB_STEPS - steps
        self.logs = tmp / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.epoch = 0.0
        self.procs: list[Proc] = []
        self._spawn = spawn  # host -> spawn function (namespaces); None: loopback
        self._world_at: tuple[str, str | None] | None = None  # (ground endpoint, host)

    def _start(self, name: str, argv: list[str], host: str | None) -> Proc:
        if self.keys is not None:
            node = argv[argv.index("--id") + 1] if "--id" in argv else argv[len(PY)]
            argv = ["tls/" + a[4:] if a.startswith("tcp/") else a for a in argv]
            argv += ["--bus-config", str(self.keys / node / "bus.json5")]
        spawn = None if host is None else (lambda *a, **k: self._spawn(host, *a, **k))
        p = Proc(name, argv, self.logs, spawn=spawn)
        self.procs.append(p)
        return p

    def ground(self, listen: list[str], *, host: str | None = None, name: str = "ground") -> Proc:
        argv = [*PY, "ground", "--mission", MISSION, "--data-dir", str(self.tmp / "ground"),
                "--database", str(self.database), "--estimate-period", "0.2",
                "--dashboard", "127.0.0.1:0", "--json"]  # fmt: skip
        for ep in listen:
            argv += ["--listen", ep]
        if self._world_at is None:
            self._world_at = (listen[0], host)
        return self._start(name, argv, host)

    def set_epoch(self, *, keep_up: bool = True) -> float:
        """Fix mission time 0 and start the world (drifters, reads) behind the first ground.

        ``keep_up=False``: the world never slows the mission down (a test that schedules a
        fault at a planning step's wall time; an agent late to start skips steps instead)."""
        self.epoch = time.time() + STARTUP_S
        if self._world_at is not None:
            ground_ep, host = self._world_at
            argv = [*PY, "world", "--mission", MISSION, "--connect", ground_ep,
                    "--first-step", str(self.first_step), "--steps", str(self.steps),
                    "--epoch", repr(self.epoch), "--time-scale", repr(TIME_SCALE),
                    "--out", str(self.tmp / "world")]  # fmt: skip
            if not keep_up:
                argv.append("--no-keep-up")
            self._start("world", argv, host)
        return self.epoch

    def step_start(self, step: float) -> float:
        """Wall time at which planning step ``step`` starts."""
        return self.epoch + step * STEP_S

    def agent(
        self,
        aid: str,
        listen: list[str],
        connect: list[str],
        *,
        host: str | None = None,
        name: str | None = None,
    ) -> Proc:
        argv = [*PY, "agent", "--id", aid, "--mission", MISSION,
                "--data-dir", str(self.tmp / aid), "--start-cell", STARTS[aid],
                "--epoch", repr(self.epoch), "--time-scale", repr(TIME_SCALE),
                "--first-step", str(self.first_step), "--steps", str(self.steps),
                "--timeout", repr(STARTUP_S + self.steps * STEP_S + 90.0), "--json"]  # fmt: skip
        for ep in listen:
            argv += ["--listen", ep]
        for ep in connect:
            argv += ["--connect", ep]
        return self._start(name or aid, argv, host)

    def expected_ids(self, agents: dict[str, Sequence[int]]) -> list[str]:
        return sorted(f"{a}-m{s}" for a, steps in agents.items() for s in steps)

    def close(self) -> None:
        for p in self.procs:
            p.kill()

    def tails(self) -> str:
        return "\n".join(p.tail() for p in self.procs)


def wait_finished(procs: Sequence[Proc], mission: Mission) -> None:
    """Every agent of ``procs`` exits 0 with every step flown and nothing queued."""
    deadline = mission.step_start(mission.steps) + 90.0
    for p in procs:
        rc = p.exit(max(5.0, deadline - time.time()))
        assert rc == 0, mission.tails()
        s = p.summary()
        assert s["finished"] and s["queued"] == 0, (s, p.tail())


def sleep_until(t: float) -> None:
    """Wait for a mission time (a fault is scheduled, not an event waited on)."""
    time.sleep(max(0.0, t - time.time()))


def free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def loopback(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


# ----------------------------------------------------------------------------- the observer


class Observer:
    """This module run as a script: prints what reaches one router (states, estimate versions)."""

    def __init__(
        self, endpoint: str, logs: Path, *, spawn: Any = None, keys: Path | None = None
    ) -> None:
        argv = [sys.executable, "-m", "tests.integration.test_faults", "observe", endpoint, MISSION]
        if keys is not None:  # a secured mission: TLS as the monitor "obs", envelopes opened
            argv.append(str(keys))
        self.err = (logs / "observer.log").open("wb")
        kw: dict[str, Any] = {"stdout": subprocess.PIPE, "stderr": self.err, "cwd": ROOT}
        if spawn is None:
            self.proc: subprocess.Popen[Any] = subprocess.Popen(argv, **kw, start_new_session=True)
        else:
            self.proc = spawn(argv, **kw)
        self.lines: list[dict[str, Any]] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            item = json.loads(raw)
            with self._cond:
                self.lines.append(item)
                self._cond.notify_all()

    def wait(self, pred: Callable[[list[dict[str, Any]]], bool], what: str) -> None:
        with self._cond:
            ok = self._cond.wait_for(lambda: pred(self.lines), WAIT_S)
        assert ok, f"observer: no {what} within {WAIT_S:.0f} s (exit {self.proc.poll()})"

    def states(self, agent: str) -> list[dict[str, Any]]:
        with self._cond:
            return [x for x in self.lines if x["kind"] == "state" and x["agent"] == agent]

    def estimates(self) -> list[dict[str, Any]]:
        with self._cond:
            return [x for x in self.lines if x["kind"] == "estimate"]

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)
        self.err.close()


def _observe_main(endpoint: str, mission: str, keys: str | None = None) -> int:
    import zenoh
    import zenoh.ext as zext

    conf = zenoh.Config()
    settings: list[tuple[str, Any]] = [
        ("mode", "client"),
        ("connect/endpoints", [endpoint]),
        ("scouting/multicast/enabled", False),
        ("transport/shared_memory/enabled", False),
        ("connect/timeout_ms", int(WAIT_S * 1000)),  # retry until the router listens
    ]
    verifier = None
    if keys is not None:
        from swarm.security import Roster, Verifier

        k = Path(keys)
        tls = "transport/link/tls"
        settings += [
            (f"{tls}/root_ca_certificate", str(k / "ca.pem")),
            (f"{tls}/connect_certificate", str(k / "obs" / "tls.pem")),
            (f"{tls}/connect_private_key", str(k / "obs" / "tls.key")),
            (f"{tls}/enable_mtls", True),
            (f"{tls}/verify_name_on_connect", False),
        ]
        verifier = Verifier(Roster.load(k / "roster.json"))
    for path, value in settings:
        conf.insert_json5(path, json.dumps(value))
    out: queue.Queue[dict[str, Any]] = queue.Queue()

    def body(sample: zenoh.Sample) -> bytes:
        raw = sample.payload.to_bytes()
        if verifier is None:
            return raw
        try:
            return verifier.open(str(sample.key_expr), raw)[1]
        except Exception:  # reported as a bad line by the decoder below
            return b""

    def on_state(sample: zenoh.Sample) -> None:
        out.put({"t": time.time(), "kind": "state", "payload": body(sample)})

    def on_estimate(sample: zenoh.Sample) -> None:
        out.put({"t": time.time(), "kind": "estimate", "payload": body(sample),
                 "chunked": str(sample.key_expr) == estimate_announce_key(mission)})  # fmt: skip

    with zenoh.open(conf) as session:
        session.declare_subscriber(agents_selector(mission, "state"), on_state)
        # as the agents subscribe: an estimate published before this router's route to a
        # (restarted) ground exists comes from the ground's cache, not only live ones
        for key in (estimate_key(mission), estimate_announce_key(mission)):  # one sample, chunked
            zext.declare_advanced_subscriber(
                session,
                key,
                on_estimate,
                history=zext.HistoryConfig(detect_late_publishers=True),
                recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True),
            )
        while True:
            item = out.get()
            try:
                if item["kind"] == "state":
                    st = decode(item["payload"], AgentState)
                    line = {"t": item["t"], "kind": "state", "agent": st.agent, "link": st.link,
                            "version": st.estimate_version, "queue": st.queue_depth,
                            "plan_step": st.plan_step, "mode": st.mode}  # fmt: skip
                else:
                    est = (
                        decode(item["payload"], EstimateAnnounce)
                        if item["chunked"]
                        else decode(item["payload"], FloodEstimate)
                    )
                    line = {"t": item["t"], "kind": "estimate", "version": est.version,
                            "time": est.time, "n": est.n_measurements,
                            "chunked": item["chunked"]}  # fmt: skip
            except Exception as e:  # a bad payload is the test's business: say it
                line = {"t": item["t"], "kind": "bad", "error": str(e)}
            print(json.dumps(line), flush=True)


# ----------------------------------------------------------------------------- the store


def store_rows(ground_dir: Path) -> dict[str, Any]:
    """What the ground's SQLite store holds (read after the ground exited)."""
    con = sqlite3.connect(ground_dir / "ground.sqlite")
    try:
        q = con.execute
        return {
            "measurements": q(
                "SELECT measurement_id, agent, step, received_at, src, seq FROM measurements"
            ).fetchall(),
            "drops": q("SELECT drop_id, agent, step FROM drops").fetchall(),
            "estimates": q("SELECT version, time FROM estimates ORDER BY row").fetchall(),
            "conflicts": q("SELECT kind, msg_id FROM conflicts").fetchall(),
        }
    finally:
        con.close()


def assert_exactly_once(rows: dict[str, Any], expected: list[str], first_step: int) -> None:
    ids = [r[0] for r in rows["measurements"]]
    assert sorted(ids) == expected, (sorted(set(expected) - set(ids)), sorted(ids))
    drops = sorted(r[0] for r in rows["drops"])
    assert drops == sorted(e.replace("-m", "-d") for e in expected)
    for mid, agent, step, *_ in rows["measurements"]:
        assert mid == f"{agent}-m{step - first_step}"
    assert rows["conflicts"] == []


def outbox_pending(data_dir: Path) -> list[tuple[str, str, int]]:
    """(kind, id, original seq) of every unacknowledged event in an agent's outbox."""
    con = sqlite3.connect(data_dir / "outbox.sqlite")
    try:
        rows = con.execute(
            "SELECT kind, msg_id, payload FROM outbox WHERE acked_at IS NULL ORDER BY seq"
        ).fetchall()
    finally:
        con.close()
    return [(k, i, decode(p).seq) for k, i, p in rows]


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The canyon PCE database, small (20 members, order 1): built once, about 3 s."""
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database

    path = tmp_path_factory.mktemp("db") / "pce-canyon-o1-m20.h5"
    build_database(load_scenario("canyon"), path, members=20, holdout=10, order=1, progress=False)
    return path


@pytest.fixture
def net() -> Iterator[Netns]:
    reason = unavailable()
    if reason is not None:
        pytest.skip(f"network namespaces not available: {reason}")
    with Netns() as n:
        yield n


# ----------------------------------------------------------------------------- 1. relay


def test_cut_ground_link_relays_through_the_peer(
    net: Netns, database: Path, tmp_path: Path
) -> None:
    """G-A cut from step 1.5 for CUT_S s: A is served through B, then direct again."""
    steps = 6 + int(np.ceil(CUT_S / STEP_S))
    for h in ("g", "a", "b"):
        net.add_host(h)
    net.link("g", "a", "10.77.1.0/30")
    net.link("g", "b", "10.77.2.0/30")
    net.link("a", "b", "10.77.3.0/30")

    def ep(host: str, peer: str, port: int) -> str:
        return f"tcp/{net.address(host, peer)}:{port}"  # tls/ for the processes (secure)

    # secured, as missions run by default: relayed data is checked end to end
    mission = Mission(tmp_path, database, steps, spawn=net.popen, secure=True)
    obs = None
    try:
        ground = mission.ground([ep("g", "a", 7447), ep("g", "b", 7447)], host="g")
        ground.wait_ready()
        mission.set_epoch()
        # A listens on its loopback too, for the observer (nothing else connects there)
        uav1 = mission.agent(
            "uav1",
            listen=[ep("a", "g", 7448), ep("a", "b", 7448), "tcp/127.0.0.1:7448"],
            connect=[ep("g", "a", 7447)],
            host="a",
        )
        uav2 = mission.agent(
            "uav2", listen=[], connect=[ep("g", "b", 7447), ep("a", "b", 7448)], host="b"
        )
        uav1.wait_ready()
        obs = Observer(
            "tls/127.0.0.1:7448", mission.logs, spawn=lambda argv, **k: net.popen("a", argv, **k),
            keys=mission.keys,
        )  # fmt: skip
        obs.wait(
            lambda ls: any(x.get("agent") == "uav1" and x["link"] == "direct" for x in ls),
            "state of uav1 with a direct ground link",
        )
        sleep_until(mission.step_start(1.5))
        t_cut = time.time()
        net.cut("a", "g")
        sleep_until(t_cut + CUT_S)
        net.restore("a", "g")
        t_restore = time.time()
        obs.wait(
            lambda ls: any(
                x.get("agent") == "uav1" and x["t"] > t_restore and x["link"] == "direct"
                for x in ls
            ),
            "direct link of uav1 after the restore",
        )
        wait_finished([uav1, uav2], mission)
        summary = ground.stop()
    except BaseException:
        print(mission.tails())
        raise
    finally:
        if obs is not None:
            obs.close()
        mission.close()

    a_states = obs.states("uav1")
    rows = store_rows(tmp_path / "ground")
    lease_s = 1.0  # the direct link is declared dead one lease after the cut
    v_before = max(x["version"] for x in a_states if x["t"] <= t_cut + lease_s)
    during = [x for x in a_states if t_cut + lease_s < x["t"] < t_restore]
    t_relayed = min(x["t"] for x in a_states if x["t"] > t_cut and x["link"] == "relayed")
    t_direct = min(x["t"] for x in a_states if x["t"] > t_restore and x["link"] == "direct")
    received = {mid: at for mid, agent, _, at, *_ in rows["measurements"] if agent == "uav1"}
    through_b = sorted(mid for mid, at in received.items() if t_cut < at < t_restore)
    print(
        f"G-A cut {CUT_S:.0f} s from mission step {(t_cut - mission.epoch) / STEP_S:.2f}: "
        f"uav1 saw the ground relayed {t_relayed - t_cut:.2f} s after the cut (state at 2 Hz), "
        f"estimate v{v_before} before, {sorted({x['version'] for x in during})} during; "
        f"uav1's measurements stored during the cut: {through_b}; "
        f"direct again {t_direct - t_restore:.2f} s after the restore"
    )
    # the ground is reached through B for the whole cut, once the lease ran out
    assert t_relayed - t_cut < lease_s + 1.0
    assert {x["link"] for x in during if x["t"] > t_relayed} == {"relayed"}, during
    # A keeps getting estimates through B (G-A drops every packet): every estimate the
    # ground published during the cut is A's (or a newer one) within a bounded delay
    latency_s = 3.0  # publish -> B -> A, and A's next state at 2 Hz, on a busy host
    published = [
        (v, t) for v, t in rows["estimates"] if t_cut + lease_s < t < t_restore - latency_s
    ]
    assert len(published) >= 2, (rows["estimates"], t_cut, t_restore)
    for v, t in published:
        assert any(x["version"] >= v and x["t"] <= t + latency_s for x in during), (v, during)
    assert max(x["version"] for x in during) > v_before
    # A's drops and measurements reach G through B: those of every step it flew that
    # started one lease after the cut and one step before the restore were stored during
    # the cut (a step it skipped, behind the clock on a slow host, made none)...
    flown = {"uav1": uav1.steps_flown(), "uav2": uav2.steps_flown()}
    for a, f in flown.items():
        assert len(f) >= steps - 3, (a, f)
    inside = [
        s for s in flown["uav1"] if t_cut + lease_s < mission.step_start(s) < t_restore - STEP_S
    ]
    assert len(inside) >= int(CUT_S / STEP_S) - 3, inside
    assert set(through_b) >= {f"uav1-m{s}" for s in inside}, (through_b, inside)
    # ...and were acknowledged through B: A's queue is empty again during the cut
    assert any(x["plan_step"] >= inside[-1] and x["queue"] == 0 for x in during), during
    # every measurement and drop stored once, nothing conflicting
    expected = mission.expected_ids(flown)
    assert summary["measurement_ids"] == expected
    assert_exactly_once(rows, expected, mission.first_step)
    # everything relayed through B verified at the ground: signed by A, nothing refused
    assert summary["bad_messages"]["dropped"] == 0
    assert not [x for x in obs.lines if x["kind"] == "bad"]
    # the direct path is back, and stays
    assert t_direct - t_restore < 10.0
    assert {x["link"] for x in obs.states("uav1") if x["t"] > t_direct} == {"direct"}


# ----------------------------------------------------------------------------- 2. crashes

#: Found by these tests, fixed since (see docs/fault-tests.md): a node restarted with the same
#: node id had the same Zenoh id (``zenoh_id(mission, node_id)``), and a publisher declared in the same
#: order gets the same entity id, with sequence numbers from 0 again. zenoh-ext keeps the last
#: sequence number of every (Zenoh id, entity id) it heard, forever, and silently drops
#: samples at or below it.
RESTART_BUG = (
    "product bug: a node restarted with the same id reuses its Zenoh id; AdvancedSubscribers"
    " that heard the previous run drop its samples until their sequence numbers pass the old"
    " ones (docs/fault-tests.md)"
)


@pytest.fixture
def loopback_mission(database: Path, tmp_path: Path) -> Iterator[Callable[[int], Mission]]:
    made: list[Mission] = []

    def make(steps: int) -> Mission:
        m = Mission(tmp_path, database, steps)
        made.append(m)
        return m

    yield make
    for m in made:
        m.close()


@pytest.fixture(scope="module")
def agent_crash(database: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A mission in which uav2 is killed with SIGKILL holding unacknowledged events, then restarted.

    uav2's only link (to the ground) goes through a TCP proxy that can swallow every byte
    (:class:`~tests.integration.test_bus_loopback.BlackholeProxy`, a firewall drop on
    loopback). It is cut from 1.8 s before step K, so the lease (1 s) has run out when uav2
    flies step K: the step's events are neither delivered nor acknowledged. uav2 is killed
    after it flew step K, the proxy restored, and uav2 restarted on its data folder.
    """
    from tests.integration.test_bus_loopback import BlackholeProxy

    # 14 steps (28 s): the restart (1 to 3 s on 2 quiet cores, 8 s and more seen on a slow
    # CI host) leaves steps to fly after it
    steps, k = 14, 3
    tmp = tmp_path_factory.mktemp("agent-crash")
    # secured, as missions run by default: the restarted agent gets its peer's drops and
    # its acks back from the publishers' caches through signature and freshness checks
    mission = Mission(tmp, database, steps, secure=True)
    p_ground, p1, p2 = free_ports(3)
    proxy = None
    try:
        ground = mission.ground([loopback(p_ground)])
        ground.wait_ready()
        proxy = BlackholeProxy(p_ground)
        mission.set_epoch()
        uav1 = mission.agent("uav1", [loopback(p1)], [loopback(p_ground)])
        args2 = ([loopback(p2)], [loopback(proxy.port)])
        uav2 = mission.agent("uav2", *args2)
        uav2.wait_step(k - 1)
        sleep_until(mission.step_start(k) - 1.8)
        proxy.cut.set()
        uav2.wait_step(k)
        time.sleep(0.3)
        uav2.kill()
        proxy.cut.clear()
        pending = outbox_pending(tmp / "uav2")
        flown_before = uav2.steps_flown()
        uav2b = mission.agent("uav2", *args2, name="uav2-restarted")
        uav2b.wait_ready()
        t_ready = time.time()
        wait_finished([uav1, uav2b], mission)
        summary = ground.stop()
    except BaseException:
        print(mission.tails())
        raise
    finally:
        mission.close()
        if proxy is not None:
            proxy.close()
    return {
        "mission": mission, "k": k, "pending": pending, "flown_before": flown_before,
        "flown_after": uav2b.steps_flown(), "t_ready": t_ready, "summary": summary,
        "flown_uav1": uav1.steps_flown(),
        "rows": store_rows(tmp / "ground"),
    }  # fmt: skip


def test_killed_agent_resumes_and_every_measurement_lands_once(agent_crash: dict[str, Any]) -> None:
    r = agent_crash
    assert r["summary"]["bad_messages"]["dropped"] == 0  # nothing refused by the secured ground
    mission, k, pending = r["mission"], r["k"], r["pending"]
    before, after = r["flown_before"], r["flown_after"]
    print(
        f"uav2 flew {before}, was killed, then flew {after}; unacknowledged at the kill: {pending}"
    )
    # the kill came with step k's drop unacknowledged in the outbox (its drifter is read at
    # the step's end, from the progress file of the restarted agent)
    assert ("drop", f"uav2-d{k}") in {(kind, i) for kind, i, _ in pending}, pending
    assert before == list(range(k + 1))
    # resumed from the progress file: no step flown twice, on to the last step; the steps
    # skipped are those it was down for (a restart takes 1 to 3 s on 2 quiet cores, more on
    # busy ones): it flies the first step that starts once it is up, or the next (it listens
    # for its peers' states first)
    up = next((s for s in range(mission.steps) if mission.step_start(s) >= r["t_ready"]), None)
    assert after, f"the restarted agent flew no step (up at step {up})"
    assert after == sorted(set(after)) and k < after[0], after
    # on to the end (a step skipped for being behind the clock on a slow host aside)
    assert len(after) >= mission.steps - after[0] - 2, after
    assert up is None or after[0] <= up + 1, (after, up)
    assert len(r["flown_uav1"]) >= mission.steps - 2, r["flown_uav1"]
    expected = mission.expected_ids({"uav1": r["flown_uav1"], "uav2": before + after})
    assert r["summary"]["measurement_ids"] == expected
    assert_exactly_once(r["rows"], expected, mission.first_step)
    # what was pending was re-sent by the restarted agent: the stored copy has another
    # sequence number than the one published before the kill (which never arrived)
    stored = {mid: (seq, at) for mid, _, _, at, _, seq in r["rows"]["measurements"]}
    for kind, mid, seq in pending:
        if kind == "measurement":
            assert stored[mid][0] != seq, (mid, seq)
            print(f"{mid} stored {stored[mid][1] - r['t_ready']:.2f} s after the restart")


@pytest.fixture(scope="module")
def ground_restart(database: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A mission in which the ground is stopped (SIGTERM) mid-step 2 and restarted a step later.

    Same data folder and port; the agents fly on while it is down. An observer on uav1's
    router records the estimates that reach it and the agents' states.
    """
    # 20 steps (40 s): the restarted ground (5 to 9 s to come up on 2 loaded cores) is up
    # with steps to spare, so its estimates reach agents that are still flying
    steps = 20
    tmp = tmp_path_factory.mktemp("ground-restart")
    mission = Mission(tmp, database, steps)
    obs = None
    try:
        p_ground, p1, p2 = free_ports(3)
        ground = mission.ground([loopback(p_ground)])
        ground.wait_ready()
        mission.set_epoch()
        uav1 = mission.agent("uav1", [loopback(p1)], [loopback(p_ground)])
        uav2 = mission.agent("uav2", [loopback(p2)], [loopback(p_ground), loopback(p1)])
        uav1.wait_ready()
        obs = Observer(loopback(p1), mission.logs)
        uav1.wait_step(2)
        uav2.wait_step(2)
        sleep_until(mission.step_start(2.5))
        first = ground.stop()
        t_down = time.time()
        sleep_until(t_down + STEP_S)  # at least one step's events are made while it is down
        ground2 = mission.ground([loopback(p_ground)], name="ground-restarted")
        ground2.wait_ready()
        t_up = time.time()
        before = first["estimate_version"]
        obs.wait(
            lambda lines: any(x["kind"] == "estimate" and x["version"] > before for x in lines),
            "estimate of the restarted ground on uav1's router",
        )
        wait_finished([uav1, uav2], mission)
        final = ground2.stop()
    except BaseException:
        print(mission.tails())
        raise
    finally:
        if obs is not None:
            obs.close()
        mission.close()
    return {
        "mission": mission, "first": first, "final": final, "t_down": t_down, "t_up": t_up,
        "estimates": obs.estimates(), "states": {a: obs.states(a) for a in ("uav1", "uav2")},
        "agents": {p.name: p.summary() for p in (uav1, uav2)}, "rows": store_rows(tmp / "ground"),
        "flown": {p.name: p.steps_flown() for p in (uav1, uav2)},
    }  # fmt: skip


def test_ground_restart_loses_no_acknowledged_measurement(ground_restart: dict[str, Any]) -> None:
    r = ground_restart
    mission, first, final = r["mission"], r["first"], r["final"]
    versions = [x["version"] for x in r["estimates"]]
    print(
        f"ground down {r['t_up'] - r['t_down']:.1f} s; stored before the stop: "
        f"{first['measurement_ids']}; estimates v{first['estimate_version']}, then up to "
        f"v{final['estimate_version']}; seen on uav1's router: {versions}; "
        f"re-sent copies: {final['duplicates']}"
    )
    # the steps each agent flew (one behind the clock on a slow host skips a step, and
    # makes no measurement for it): few skipped, and flying on after the restart
    flown = r["flown"]
    for a, f in flown.items():
        assert len(f) >= mission.steps - 4, (a, f)
        assert any(mission.step_start(s) > r["t_up"] for s in f), (a, f, r["t_up"])
    expected = mission.expected_ids(flown)
    # stored (so acknowledged) before the stop: steps 0 and 1 of both, and still there
    assert set(first["measurement_ids"]) >= set(
        mission.expected_ids({a: [s for s in f if s < 2] for a, f in flown.items()})
    )
    assert set(first["measurement_ids"]) <= set(expected)
    assert final["measurement_ids"] == expected
    assert_exactly_once(r["rows"], expected, mission.first_step)
    # estimates continue with new versions after the restart, none reused
    assert final["estimate_version"] > first["estimate_version"]
    assert [v for v, _ in r["rows"]["estimates"]] == list(range(1, final["estimate_version"] + 1))
    # each version once; in order on each key (one sample, or announced in chunks: Zenoh
    # orders a publisher's samples on one key, not across two)
    assert len(versions) == len(set(versions)), versions
    for chunked in (False, True):
        on_key = [x["version"] for x in r["estimates"] if x["chunked"] is chunked]
        assert on_key == sorted(on_key), (chunked, on_key)
    assert any(v > first["estimate_version"] for v in versions), versions


def test_agents_adopt_the_estimates_of_a_restarted_ground(ground_restart: dict[str, Any]) -> None:
    """The first estimate of the new ground that reaches uav1's router is uav1's within 2 s."""
    before = ground_restart["first"]["estimate_version"]
    after = [e for e in ground_restart["estimates"] if e["version"] > before]
    assert after, "no estimate of the restarted ground reached uav1's router"
    e0 = after[0]
    seen = [x["version"] for x in ground_restart["states"]["uav1"] if x["t"] > e0["t"]]
    window = [
        x["version"] for x in ground_restart["states"]["uav1"] if e0["t"] < x["t"] <= e0["t"] + 2.0
    ]
    print(
        f"old ground: up to v{before}; v{e0['version']} reached uav1's router; uav1's estimate "
        f"in the 2 s after: {window}, until its exit: {sorted(set(seen))}; final estimate of "
        f"each agent: { {a: s['estimate_version'] for a, s in ground_restart['agents'].items()} }"
    )
    assert window, "uav1 exited within 2 s of the estimate"
    assert max(window) >= e0["version"], window


def test_a_node_restarted_with_its_id_is_heard_from_its_first_reliable_sample() -> None:
    """The bus-level cause of the failure above, deterministic: a process publishes 5 reliable
    events as ``uav-1`` and exits; started again, it publishes 5 more, which never arrive."""
    from swarm.bus.config import BusConfig
    from swarm.bus.node import BusNode

    port = free_ports(1)[0]
    got: list[str] = []
    cond = threading.Condition()

    def on_drop(key: str, msg: Message) -> None:
        assert isinstance(msg, DropEvent)
        with cond:
            got.append(msg.drop_id)
            cond.notify_all()

    with BusNode(
        BusConfig(listen=[loopback(port)]), mission=MISSION, node_id="ground", role="ground"
    ) as ground:
        ground.subscribe(drop_key(MISSION, "uav-1"), on_drop)
        for run in range(2):
            res = subprocess.run(
                [sys.executable, "-m", "tests.integration.test_faults", "publish", loopback(port),
                 MISSION, str(run)],
                cwd=ROOT, capture_output=True, text=True, timeout=WAIT_S,
            )  # fmt: skip
            assert res.returncode == 0, res.stderr[-2000:]
            want = 5 * (run + 1)
            with cond:
                cond.wait_for(lambda: len(got) >= want, 5.0)  # noqa: B023 (called here)
    print(f"received: {got}")
    assert got == [f"run{r}-{i}" for r in range(2) for i in range(5)]


def _publish_main(endpoint: str, mission: str, run: int) -> int:
    """Publish 5 reliable drops as ``uav-1``, keep the publisher up 1 s, exit."""
    from swarm.bus.config import BusConfig
    from swarm.bus.node import BusNode
    from tests.unit.test_messages import drop_event

    key = drop_key(mission, "uav-1")
    with BusNode(
        BusConfig(connect=[endpoint]), mission=mission, node_id="uav-1", role="agent"
    ) as n:
        if not n.links.wait_alive("ground", timeout=WAIT_S):
            return 1
        for i in range(5):
            msg = drop_event(mission=mission, seq=1000 * (run + 1) + i, drop_id=f"run{run}-{i}")
            n.publish_reliable(key, msg)
        time.sleep(1.0)  # recovery of a lost sample needs the publisher (its cache)
    return 0


# ----------------------------------------------------------------------------- 3. bad payloads


def _valid(cls: type[Message], mission: str = MISSION) -> Message:
    from tests.unit.test_messages import FACTORIES

    return FACTORIES[cls](mission=mission)


def _bad_payloads(cls: type[Message]) -> dict[str, bytes]:
    """Malformed payloads for a key that carries ``cls``."""
    good = encode(_valid(cls))
    body = msgpack.unpackb(good, raw=False)
    arrays = [
        k for k, v in body.items() if isinstance(v, dict) and set(v) == {"dtype", "shape", "data"}
    ]
    other = Measurement if cls is not Measurement else DropEvent
    out = {
        "random bytes": np.random.default_rng(3).bytes(200) + b"\xc1",
        "wrong schema": msgpack.packb(dict(body, schema=99), use_bin_type=True),
        "not a map": msgpack.packb([1, 2, 3]),
        "truncated": good[: len(good) - 9],
        "another type": encode(_valid(other)),
        "another mission": encode(_valid(cls, mission="another_mission")),
        "huge declared length": b"\xc6\xff\xff\xff\xf0" + b"\x00" * 16,
    }
    if cls.MAX_BYTES <= 1 << 20:
        out["oversized"] = msgpack.packb(dict(body, src="x" * cls.MAX_BYTES), use_bin_type=True)
    if arrays:
        a = arrays[0]
        huge = dict(body, **{a: dict(body[a], shape=[2**40, *body[a]["shape"][1:]], data=b"")})
        short = dict(body, **{a: dict(body[a], data=body[a]["data"][: len(body[a]["data"]) // 2])})
        out["huge declared shape"] = msgpack.packb(huge, use_bin_type=True)
        out["truncated array"] = msgpack.packb(short, use_bin_type=True)
    else:
        fake = {"dtype": "<f8", "shape": [2**40, 2], "data": b""}
        field = next(
            k for k in body if k not in ("type", "schema", "src", "seq", "time", "mission")
        )
        out["huge array in a scalar field"] = msgpack.packb(
            dict(body, **{field: fake}), use_bin_type=True
        )
    return out


def test_malformed_payloads_on_every_subscribed_key(
    loopback_mission: Callable[[int], Mission], tmp_path: Path
) -> None:
    import zenoh

    steps = 6
    mission = loopback_mission(steps)
    p_ground, p1, p2 = free_ports(3)
    ground = mission.ground([loopback(p_ground)])
    ground.wait_ready()
    mission.set_epoch()
    uav1 = mission.agent("uav1", [loopback(p1)], [loopback(p_ground)])
    uav2 = mission.agent("uav2", [loopback(p2)], [loopback(p_ground), loopback(p1)])
    m = MISSION
    # every key a process subscribes to (and one nobody does), with the type it carries
    keys: dict[str, type[Message]] = {
        drop_key(m, "uav1"): DropEvent,  # ground, both agents
        drop_key(m, "mallory"): DropEvent,
        measurement_key(m, "uav1"): Measurement,  # ground
        measurement_key(m, "mallory"): Measurement,
        estimate_key(m): FloodEstimate,  # agents
        database_key(m): DatabaseAnnounce,
        ack_key(m, "uav1"): Ack,  # uav1 only
        ack_key(m, "uav2"): Ack,  # uav2 only
        state_key(m, "mallory"): AgentState,  # agents
        plan_key(m, "mallory"): PlanIntent,  # nobody
    }
    subscriptions = {
        # the ground's service, and its dashboard (agents' states and plans)
        "ground": [
            agents_selector(m, "drop"),
            agents_selector(m, "measurement"),
            agents_selector(m, "state"),
            agents_selector(m, "plan"),
        ],
        **{
            a: [
                estimate_key(m),
                database_key(m),
                ack_key(m, a),
                agents_selector(m, "state"),
                agents_selector(m, "drop"),
            ]
            for a in ("uav1", "uav2")
        },
    }
    batch = [(key, p) for key, cls in keys.items() for p in _bad_payloads(cls).values()]
    rounds = 2
    expected: dict[str, DecodeStats] = {name: DecodeStats() for name in subscriptions}
    from swarm.bus.node import decode_on

    for name, selectors in subscriptions.items():
        for key, payload in batch:
            for sel in selectors:
                if zenoh.KeyExpr(sel).intersects(zenoh.KeyExpr(key)):
                    for _ in range(rounds):
                        assert decode_on(key, payload, expected[name]) is None, (key, payload)
    conf = zenoh.Config()
    for path, value in (
        ("mode", "client"),
        ("connect/endpoints", [loopback(p_ground)]),
        ("scouting/multicast/enabled", False),
    ):
        conf.insert_json5(path, json.dumps(value))
    try:
        with zenoh.open(conf) as session:
            pubs = {
                key: session.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                )
                for key in keys
            }
            deadline = time.monotonic() + WAIT_S
            for key, pub in pubs.items():
                if key == plan_key(m, "mallory"):
                    continue
                # a MatchingStatus object, whatever zenoh's stub says (bool)
                while not pub.matching_status.matching:  # type: ignore[attr-defined]
                    assert time.monotonic() < deadline, f"no subscriber matches {key}"
                    time.sleep(0.05)
            for r in range(rounds):
                sleep_until(mission.step_start(1.5 + 2 * r))
                for key, payload in batch:
                    pubs[key].put(payload)
                    time.sleep(0.005)
            wait_finished([uav1, uav2], mission)
        summary = ground.stop()
    except BaseException:
        print(mission.tails())
        raise

    got = {
        "ground": summary["bad_messages"],
        **{a.name: a.summary()["bad_messages"] for a in (uav1, uav2)},
    }
    for name, stats in expected.items():
        want = stats.snapshot()
        print(
            f"{name}: dropped {got[name]['dropped']} (expected {want['dropped']}), {got[name]['by_reason']}"
        )
        assert got[name]["dropped"] == want["dropped"] > 0
        assert got[name]["by_reason"] == want["by_reason"]
        assert got[name]["entries"] == want["entries"]
    reasons = {"not_msgpack", "schema", "type", "value", "too_large", "field"}
    assert set(expected["ground"].snapshot()["by_reason"]) >= reasons
    assert set(expected["uav1"].snapshot()["by_reason"]) >= reasons | {"array"}
    for s in (summary, *(a.summary() for a in (uav1, uav2))):
        assert s["bus"]["handler_errors"] == 0, s["bus"]
    flown = {a.name: a.steps_flown() for a in (uav1, uav2)}
    assert all(len(f) >= steps - 2 for f in flown.values()), flown
    expected_ids = mission.expected_ids(flown)
    assert summary["measurement_ids"] == expected_ids
    assert_exactly_once(store_rows(tmp_path / "ground"), expected_ids, mission.first_step)


# ----------------------------------------------------------------------------- 4. a frozen ground

#: The ground is frozen (SIGSTOP) from this long before planning step FREEZE_STEP (or a later
#: one, if the agents were late to start) starts...
FREEZE_BEFORE_S = 1.8
#: ...to this long after it (2.3 s in all: more than two leases of 1 s)
FREEZE_AFTER_S = 0.5
FREEZE_STEP = 3
#: every agent's uplink is back this long after SIGCONT (its queued events stored)
RECOVER_S = 5.0


def outbox_events(data_dir: Path) -> list[tuple[str, str, float, float | None]]:
    """(kind, id, put_at, acked_at) of every event of an agent's outbox (it may be running)."""
    con = sqlite3.connect(f"file:{data_dir / 'outbox.sqlite'}?mode=ro", uri=True, timeout=10)
    try:
        rows = con.execute("SELECT kind, msg_id, put_at, acked_at FROM outbox ORDER BY seq")
        return [(str(k), str(i), float(p), a) for k, i, p, a in rows.fetchall()]
    finally:
        con.close()


def stored_at(ground_dir: Path) -> dict[tuple[str, str], float]:
    """(kind, id) -> received_at of every drop and measurement in the ground's store."""
    con = sqlite3.connect(f"file:{ground_dir / 'ground.sqlite'}?mode=ro", uri=True, timeout=10)
    try:
        out = {
            ("drop", i): float(t) for i, t in con.execute("SELECT drop_id, received_at FROM drops")
        }
        for i, t in con.execute("SELECT measurement_id, received_at FROM measurements"):
            out["measurement", i] = float(t)
        return out
    finally:
        con.close()


def test_a_ground_frozen_past_the_lease_gets_every_uplink_back(
    loopback_mission: Callable[[int], Mission], tmp_path: Path
) -> None:
    """SIGSTOP the ground across a step for 2.3 s (two leases), SIGCONT it: within RECOVER_S
    every agent's queued events are stored, and every later one within RECOVER_S of its send;
    nothing lost, nothing stored twice."""
    steps = 10
    mission = loopback_mission(steps)
    p_ground, p1, p2 = free_ports(3)
    ground = mission.ground([loopback(p_ground)])
    ground.wait_ready()
    mission.set_epoch(keep_up=False)  # the freeze is scheduled at a step's wall time
    uav1 = mission.agent("uav1", [loopback(p1)], [loopback(p_ground)])
    uav2 = mission.agent("uav2", [loopback(p2)], [loopback(p_ground), loopback(p1)])
    agents = (uav1, uav2)
    try:
        for a in agents:  # flying (a step skipped behind the clock on a slow host is fine)
            a.wait_for(lambda a=a: bool(a.steps_flown()), "a first step")
        # step FREEZE_STEP, or the first whose freeze is still ahead (agents late to start)
        k = FREEZE_STEP
        while mission.step_start(k) - FREEZE_BEFORE_S < time.time() + 0.2:
            k += 1
        assert k <= steps - 3, f"the agents started too late for a freeze: step {k}"
        sleep_until(mission.step_start(k) - FREEZE_BEFORE_S)
        ground.signal(signal.SIGSTOP)
        t_stop = time.time()
        sleep_until(mission.step_start(k) + FREEZE_AFTER_S)
        ground.signal(signal.SIGCONT)
        t_cont = time.time()
        assert t_cont - t_stop >= 2.0  # two leases
        # fail fast: what each agent had queued by SIGCONT is stored RECOVER_S later
        sleep_until(t_cont + RECOVER_S + 0.5)
        stored = stored_at(tmp_path / "ground")
        for a in agents:
            queued = [(kind, i) for kind, i, put, _ in outbox_events(tmp_path / a.name)
                      if put <= t_cont]  # fmt: skip
            missing = [e for e in queued if e not in stored]
            assert not missing, (
                f"{a.name}: uplink dead {RECOVER_S + 0.5:.1f} s after SIGCONT: {missing} not "
                f"stored\n{mission.tails()}"
            )
        wait_finished(agents, mission)
        summary = ground.stop()
    except BaseException:
        print(mission.tails())
        raise
    stored = stored_at(tmp_path / "ground")
    # per agent, its uplink is back (s after SIGCONT) when the events it queued while the
    # ground was frozen, and the first it made after, are stored; and the worst delay of a
    # later event from its send
    back: dict[str, float] = {}
    later: dict[str, float] = {}
    for a in agents:
        events = outbox_events(tmp_path / a.name)
        after = [(kind, i, put) for kind, i, put, _ in events if put > t_cont]
        assert after, f"{a.name} made no event after the SIGCONT: {events}"
        firsts = [(kind, i) for kind, i, put, _ in events if t_stop <= put <= t_cont]
        firsts.append(after[0][:2])
        back[a.name] = round(max(stored.get(e, math.inf) - t_cont for e in firsts), 2)
        later[a.name] = round(
            max(stored.get((kind, i), math.inf) - put for kind, i, put in after), 2
        )
    reopens = {a.name: a.summary()["bus"]["reopens"] for a in agents}
    print(
        f"ground frozen {t_cont - t_stop:.2f} s from mission step "
        f"{(t_stop - mission.epoch) / STEP_S:.2f}; frozen-ground result "
        + json.dumps({"back_s": back, "later_s": later, "reopens": reopens})
    )
    for a in agents:
        assert back[a.name] <= RECOVER_S and later[a.name] <= RECOVER_S, (a.name, back, later)
    # every step from the freeze on flown (an agent late to start skipped the first ones)
    flown = {a.name: a.steps_flown() for a in agents}
    assert all(set(f) >= set(range(k, steps)) for f in flown.values()), (k, flown)
    expected = mission.expected_ids(flown)
    assert summary["measurement_ids"] == expected
    assert_exactly_once(store_rows(tmp_path / "ground"), expected, mission.first_step)


if __name__ == "__main__":
    if len(sys.argv) in (4, 5) and sys.argv[1] == "observe":
        sys.exit(_observe_main(sys.argv[2], sys.argv[3], *sys.argv[4:5]))
    if len(sys.argv) == 5 and sys.argv[1] == "publish":
        sys.exit(_publish_main(sys.argv[2], sys.argv[3], int(sys.argv[4])))
    sys.exit(
        "usage: python -m tests.integration.test_faults observe ENDPOINT MISSION\n"
        "       python -m tests.integration.test_faults publish ENDPOINT MISSION RUN"
    )
