"""Multi-hop relay: a UAV's data reaches the ground through a chain of peers, and back.

Four hosts are network namespaces (``netns.py``): G runs the ground, A runs
``uav1``, B ``uav2`` and C ``uav3``. Every UAV has a radio link to G, and the
UAVs are in a line, A-B-C (A and C are out of each other's range)::

          G
        / | \\
       A--B--C

The links are cut and restored in sequence, each phase :data:`PHASE_S` long:

1. G-A cut: A reaches G through B (A -> B -> G, two radio hops);
2. G-B cut too: only C is in ground range, A's data goes A -> B -> C -> G
   (three hops) and B's B -> C -> G;
3. G-B restored: A -> B -> G again;
4. G-A restored: every UAV direct.

Two observers (plain Zenoh clients, ``test_faults.Observer``) watch: one on
G's router sees every agent's ``AgentState`` (published at 2 Hz), so the
longest silence of ``uav1`` at G around a cut is the uplink's failover time;
one on A's router sees A's own state (``link``) and the estimates that reach A.
The ground's store, read after it exited, says what was stored once.

The mission runs secured (mTLS, signed payloads), as missions do by default:
what is relayed through two peers is verified at the ground as signed by A.
Skipped without root, ``ip`` or ``nft``.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from typing import Any

import pytest

from tests.integration.netns import Netns
from tests.integration.test_faults import (
    STEP_S,
    Mission,
    Observer,
    assert_exactly_once,
    database,  # noqa: F401  (the module's fixture)
    net,  # noqa: F401  (the module's fixture)
    sleep_until,
    store_rows,
    wait_finished,
)

pytestmark = pytest.mark.slow

#: Length of each phase of cuts and restores, s (five planning steps at the fault tests' pace).
PHASE_S = 10.0
#: Zenoh's lease: a silent link is declared dead after about this long.
LEASE_S = 1.0
#: The target: the uplink of a UAV is back within this long of a cut that adds a hop.
FAILOVER_S = 3.0
#: A restored link breaks no path, but the routers re-route onto it: a bound on the
#: silence that causes (3.05 s was seen once in 7 runs at load 12-17, 2026-12-22).
REROUTE_S = 5.0


def silence(states: list[dict[str, Any]], t0: float, t1: float) -> float:
    """The longest gap between consecutive states seen in [t0, t1] (bounds included)."""
    ts = [t0, *sorted(x["t"] for x in states if t0 < x["t"] < t1), t1]
    return max(b - a for a, b in itertools.pairwise(ts))


def test_a_chain_of_peers_relays_three_hops_and_fails_over(
    net: Netns,  # noqa: F811
    database: Path,  # noqa: F811
    tmp_path: Path,
) -> None:
    steps = 4 + int(4 * PHASE_S / STEP_S)
    for h in ("g", "a", "b", "c"):
        net.add_host(h)
    net.link("g", "a", "10.78.1.0/30")
    net.link("g", "b", "10.78.2.0/30")
    net.link("g", "c", "10.78.3.0/30")
    net.link("a", "b", "10.78.4.0/30")
    net.link("b", "c", "10.78.5.0/30")

    def ep(host: str, peer: str, port: int) -> str:
        return f"tcp/{net.address(host, peer)}:{port}"  # tls/ for the processes (secure)

    mission = Mission(tmp_path, database, steps, spawn=net.popen, secure=True)
    obs_g = obs_a = None
    try:
        ground = mission.ground(
            [ep("g", "a", 7447), ep("g", "b", 7447), ep("g", "c", 7447), "tcp/127.0.0.1:7447"],
            host="g",
        )
        ground.wait_ready()
        mission.set_epoch()
        uav1 = mission.agent(
            "uav1",
            listen=[ep("a", "b", 7448), "tcp/127.0.0.1:7448"],
            connect=[ep("g", "a", 7447)],
            host="a",
        )
        uav2 = mission.agent(
            "uav2",
            listen=[ep("b", "c", 7448)],
            connect=[ep("g", "b", 7447), ep("a", "b", 7448)],
            host="b",
        )
        uav3 = mission.agent(
            "uav3", listen=[], connect=[ep("g", "c", 7447), ep("b", "c", 7448)], host="c"
        )
        for p in (uav1, uav2, uav3):
            p.wait_ready()
        (mission.logs / "g").mkdir()
        obs_g = Observer(
            "tls/127.0.0.1:7447", mission.logs / "g", keys=mission.keys,
            spawn=lambda argv, **k: net.popen("g", argv, **k),
        )  # fmt: skip
        obs_a = Observer(
            "tls/127.0.0.1:7448", mission.logs, keys=mission.keys,
            spawn=lambda argv, **k: net.popen("a", argv, **k),
        )  # fmt: skip
        obs_a.wait(
            lambda ls: any(x.get("agent") == "uav1" and x["link"] == "direct" for x in ls),
            "state of uav1 with a direct ground link",
        )
        sleep_until(mission.step_start(1.5))
        t = [time.time()]
        net.cut("a", "g")
        sleep_until(t[0] + PHASE_S)
        t.append(time.time())
        net.cut("b", "g")
        sleep_until(t[0] + 2 * PHASE_S)
        t.append(time.time())
        net.restore("b", "g")
        sleep_until(t[0] + 3 * PHASE_S)
        t.append(time.time())
        net.restore("a", "g")
        obs_a.wait(
            lambda ls: any(
                x.get("agent") == "uav1" and x["t"] > t[3] and x["link"] == "direct" for x in ls
            ),
            "direct link of uav1 after the last restore",
        )
        # the world slows the mission down on a busy host: wait for the agents, not the plan
        for p in (uav1, uav2, uav3):
            p.wait_for(lambda p=p: p.proc.poll() is not None, "exit", timeout=steps * 4 * STEP_S)
        wait_finished([uav1, uav2, uav3], mission)
        summary = ground.stop()
    except BaseException:
        print(mission.tails())
        raise
    finally:
        for o in (obs_g, obs_a):
            if o is not None:
                o.close()
        mission.close()

    rows = store_rows(tmp_path / "ground")
    at_g = {a: obs_g.states(a) for a in ("uav1", "uav2", "uav3")}
    a_states = obs_a.states("uav1")
    ends = [*t, t[3] + PHASE_S]
    # the uplink's failover: the longest silence of a UAV at G after each change of its path
    gaps = {
        "A cut (A-B-G)": silence(at_g["uav1"], t[0] - 0.5, t[0] + PHASE_S / 2),
        "B cut (A-B-C-G)": silence(at_g["uav1"], t[1] - 0.5, t[1] + PHASE_S / 2),
        "B cut (B-C-G)": silence(at_g["uav2"], t[1] - 0.5, t[1] + PHASE_S / 2),
        "B restored (A-B-G)": silence(at_g["uav1"], t[2] - 0.5, t[2] + PHASE_S / 2),
        "A restored (A-G)": silence(at_g["uav1"], t[3] - 0.5, t[3] + PHASE_S / 2),
    }
    received = {mid: at for mid, agent, _, at, *_ in rows["measurements"] if agent == "uav1"}
    per_phase = [
        sorted(m for m, at in received.items() if ends[i] + LEASE_S < at < ends[i + 1])
        for i in range(4)
    ]
    versions = [
        sorted({x["version"] for x in a_states if ends[i] + LEASE_S < x["t"] < ends[i + 1]})
        for i in range(4)
    ]
    print(
        "relay chain: uav1's longest silence at G after each change: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in gaps.items())
        + f"; uav1's measurements stored per phase {[len(p) for p in per_phase]}; "
        f"estimate versions at A per phase {[(v[0], v[-1]) if v else () for v in versions]}; "
        f"duplicates at the ground {summary['duplicates']}"
    )
    for what, gap in gaps.items():
        assert gap <= (FAILOVER_S if "cut" in what else REROUTE_S), (what, gaps)
    # A says relayed through phases 1-3, and direct again after the last restore
    for i in range(3):
        inside = {x["link"] for x in a_states if ends[i] + 2 * LEASE_S < x["t"] < ends[i + 1]}
        assert inside == {"relayed"}, (i, inside)
    t_direct = min(x["t"] for x in a_states if x["t"] > t[3] and x["link"] == "direct")
    assert t_direct - t[3] < 10.0
    # in every phase, A's measurements reach G and new estimates reach A (both ways)
    for i in range(4):
        assert per_phase[i], (i, per_phase)
        before = max(x["version"] for x in a_states if x["t"] <= ends[i] + LEASE_S)
        assert versions[i] and versions[i][-1] > before, (i, before, versions)
    # every measurement and drop stored once, nothing conflicting, nothing refused
    flown = {a: p.steps_flown() for a, p in (("uav1", uav1), ("uav2", uav2), ("uav3", uav3))}
    for a, f in flown.items():
        assert len(f) >= steps - 3, (a, f)
    expected = mission.expected_ids(flown)
    assert summary["measurement_ids"] == expected
    assert_exactly_once(rows, expected, mission.first_step)
    assert summary["bad_messages"]["dropped"] == 0
