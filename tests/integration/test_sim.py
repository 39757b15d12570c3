"""``swarm sim``: ground and agents as real processes over real Zenoh on loopback."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest


def test_sim_lands_every_measurement_once_and_relays_a_cut_agent(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "3", "--steps", "5",
         "--speedup", "30", "--members", "20", "--order", "1", "--startup", "8",
         "--cut-link", "uav3@90-270", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    rep = json.loads(res.stdout)
    # every step flown landed once; a step an agent flew none of (behind the clock on a
    # slow host: the sim says which) made no measurement, and there are few of them
    not_flown = rep["steps_not_flown"]
    assert rep["exactly_once"] and rep["measurements_stored"] == 15 - not_flown
    assert not_flown <= 3, rep["skipped_steps"]
    assert rep["lost_measurements"] == 0
    # agents that planned a step from the same data chose the same joint plan; plans may
    # differ only where one of them planned before a peer's drop or an estimate reached it
    assert rep["plan_disagreements_same_inputs"] == 0
    assert rep["estimate_version"] >= 2
    assert rep["ground"]["bad_messages"]["dropped"] == 0
    # the canyon's estimates with their local surrogate are over 1 MiB: packed, in chunks
    sent = rep["ground"]["estimates_sent"]
    assert sent["chunks"] >= 1 and sent["last"]["bytes"] < sent["last"]["payload"] / 10
    # the hidden truth came from the world process, and only its summary names it
    world = json.loads((out / "world" / "world.json").read_text())
    assert rep["param_truth"] == world["param_truth"] and world["served"]["reads"] >= 15 - not_flown
    assert len(rep["criterion_per_step"]) == 5 and len(rep["param_estimate"]) == 4
    # uav3's ground link went through a peer while cut, and it said so
    assert [o["agent"] for o in rep["link_outages"]] == ["uav3"]
    states = [s for _, s in rep["uav"]["uav3"]["link_log"]]
    assert "relayed" in states or "lost" in states
    assert rep["relayed_messages"] >= 1
    assert 0 < rep["coverage_pct"] <= 100
    tracks = json.loads((out / "tracks.geojson").read_text())
    assert {f["properties"]["agent"] for f in tracks["features"]} == {"uav1", "uav2", "uav3"}
    drifters = json.loads((out / "world" / "drifters.geojson").read_text())
    assert len(drifters["features"]) == 15 - not_flown
    # GeoJSON is WGS84 lon/lat: the canyon's grid lies in UTM 11N near 118.3 W, 34.3 N
    for f in tracks["features"] + drifters["features"]:
        lon, lat = np.array(f["geometry"]["coordinates"]).T
        assert (
            (-118.4 < lon).all()
            and (lon < -118.2).all()
            and (34.2 < lat).all()
            and (lat < 34.4).all()
        )
    for name in ("report.json", "report.md", "mission.png", "uncertainty.png",
                 "ground/ground.sqlite", "logs/ground.log", "logs/world.log"):  # fmt: skip
        assert (out / name).stat().st_size > 0
    # secured by default: the run's own keys, mutual TLS, signed payloads, nothing dropped
    assert rep["security"] == {"secure": True, "links": "mutual TLS", "signed_payloads": True,
                               "ground_dropped": {}}  # fmt: skip
    assert (out / "keys" / "roster.json").is_file()
    assert "security: mutual TLS links, signed payloads" in (out / "report.md").read_text()


def test_sim_insecure_says_so(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "1", "--steps", "1",
         "--members", "20", "--order", "1", "--startup", "6", "--dashboard", "off",
         "--insecure", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert "WARNING: --insecure: plain TCP links and unsigned payloads" in res.stderr
    rep = json.loads(res.stdout)
    assert rep["security"]["secure"] is False and rep["measurements_stored"] == 1
    assert "security: NONE" in (out / "report.md").read_text()


def test_sim_on_the_reduced_database(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "2", "--steps", "3",
         "--members", "20", "--order", "1", "--dashboard", "off", "--reduced",
         "--no-progress", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    rep = json.loads(res.stdout)
    assert rep["measurements_stored"] == 6 and rep["lost_measurements"] == 0
    served = rep["ground"]["agent_database"]
    assert served["path"].endswith("-reduced.h5")
    dense = next(out.glob("pce-canyon-o1-m20.h5")).stat().st_size
    assert served["bytes"] < dense / 5  # what the radio carried
    for uav in ("uav1", "uav2"):  # every plan was made on it
        plans = json.loads((out / uav / "report.json").read_text())["plans"]
        assert len(plans) == 3 and {p["inputs"]["database"] for p in plans} == {served["sha256"]}


def test_sim_bad_cut_link_is_one_line(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--cut-link", "uav9@10-20",
         "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2
    assert (
        res.stderr.startswith("swarm: error: --cut-link uav9") and len(res.stderr.splitlines()) == 1
    )


def test_sim_bad_input_is_one_line(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--steps", "99", "--members", "20",
         "--order", "1", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.startswith("swarm: error: --steps 99") and len(res.stderr.splitlines()) == 1


def _procs_under(marker: str) -> list[int]:
    """PIDs of live processes whose command line names ``marker`` (the run's folder)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = next(
                (ln for ln in (d / "status").read_text().splitlines() if ln.startswith("State:")),
                "",
            )
        except OSError:
            continue
        if marker in cmd and "zombie" not in state:
            pids.append(int(d.name))
    return pids


def _start_until_agents_fly(out: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "2", "--steps", "20",
         "--members", "20", "--order", "1", "--startup", "4", "--dashboard", "off",
         "--insecure", "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    end = time.monotonic() + 240
    while time.monotonic() < end:  # every agent up, and the mission under way
        logs = [out / "logs" / f"uav{i}.log" for i in (1, 2)]
        if all(p.exists() and "step 1" in p.read_text(errors="replace") for p in logs):
            return proc
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the agents never reached step 1")


@pytest.mark.slow
def test_sigterm_stops_every_child_and_writes_the_report_so_far(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = _start_until_agents_fly(out)
    children = _procs_under(str(out))
    assert len(children) >= 4  # ground, world, two agents
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err[-2000:]
    assert "swarm sim: interrupted; the report so far is in" in err and "Traceback" not in err
    assert _procs_under(str(out)) == []  # nothing outlives it (ports freed with them)
    rep = json.loads((out / "report.json").read_text())
    assert rep["interrupted"] is True and rep["steps"] == 20
    # what the ground stored is in it (its final summary), and none of it is called missing
    assert rep["measurements_stored"] == rep["ground"]["measurements"]
    assert rep["ground"]["final"] is True
    stored = {f"uav{i}-m{s}" for i in (1, 2) for s in range(20)} - set(rep["missing"])
    assert len(stored) >= rep["measurements_stored"]
    assert "INTERRUPTED" in (out / "report.md").read_text()


@pytest.mark.slow
def test_children_die_with_a_killed_sim(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = _start_until_agents_fly(out)
    assert len(_procs_under(str(out))) >= 4
    proc.kill()  # SIGKILL: no handler runs; the kernel tells each child (PR_SET_PDEATHSIG)
    proc.communicate(timeout=30)
    end = time.monotonic() + 30
    while _procs_under(str(out)) and time.monotonic() < end:
        time.sleep(0.2)
    assert _procs_under(str(out)) == [], _survivors(out)
    for log in (out / "logs").glob("*.log"):  # a stop that hung and was ended: say where
        text = log.read_text(errors="replace")
        if "most recent call first" in text:
            warnings.warn(
                f"{log.name}: its stop hung past the grace:\n{text[-4000:]}", stacklevel=1
            )


def _survivors(out: Path) -> str:
    """What outlived the sim: each survivor's command line and the last lines of every log."""
    lines = []
    for pid in _procs_under(str(out)):
        with contextlib.suppress(OSError):
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            lines.append(f"{pid}: {cmd[:300]}")
    for log in sorted((out / "logs").glob("*.log")):
        tail = log.read_text(errors="replace").splitlines()[-40:]
        lines.append(f"--- {log.name}\n" + "\n".join(tail))
    return "\n".join(lines)


@pytest.mark.slow
def test_the_report_is_written_before_the_linger(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "1", "--steps", "2",
         "--members", "20", "--order", "1", "--startup", "4", "--dashboard", "127.0.0.1:0",
         "--linger", "300", "--insecure", "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        end = time.monotonic() + 240
        while not (out / "report.json").exists() and time.monotonic() < end:
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.2)
        rep = json.loads((out / "report.json").read_text())
        assert proc.poll() is None  # still lingering, the report already there
        assert rep["interrupted"] is False and rep["measurements_stored"] == 2
        assert rep["exactly_once"] and (out / "report.md").exists()
        proc.send_signal(signal.SIGINT)  # Ctrl-C ends the linger: a normal end
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err[-2000:]
        assert "linger ended" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert _procs_under(str(out)) == []


@pytest.mark.slow
def test_a_killed_agent_is_reported_from_what_it_recorded(tmp_path: Path) -> None:
    """uav2 SIGKILLed mid-mission: the report counts what it flew and sent from its own report
    file and the ground's store; what it never made is 'not measured', not 'lost'."""
    out = tmp_path / "sim"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "2", "--steps", "8",
         "--members", "20", "--order", "1", "--startup", "4", "--dashboard", "off",
         "--insecure", "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        log2 = out / "logs" / "uav2.log"
        end = time.monotonic() + 240
        while time.monotonic() < end:
            if log2.exists() and "step 3, dropped" in log2.read_text(errors="replace"):
                break
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.1)
        (pid,) = [p for p in _procs_under(str(out / "uav2")) if p != proc.pid]
        import os

        os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1 and "uav2 exited early: uav2 with -9" in err, err[-2000:]
    rep = json.loads((out / "report.json").read_text())
    # what uav2 flew before it died comes from its report file, not its (lost) last words
    u2 = rep["uav"]["uav2"]
    assert u2["distance_m"] is not None and u2["distance_m"] > 100.0
    stored = rep["measurements_stored"]
    assert rep["missing"] == []  # nothing sent was lost
    assert rep["not_measured"] == [m for m in rep["not_measured"] if m.startswith("uav2-")]
    assert stored >= 8 + 3  # uav1's eight, and uav2's first three at least
    # the silence of the dead agent, to the end
    assert any(q["agent"] == "uav2" and q["to_s"] is None for q in rep["silences"])
