"""Identity slots (``swarm keys init --slots N``) and their claims (``swarm agent --claim``)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from swarm.security import Roster
from swarm.security.slots import ClaimError, claim_identity, read_slots


def _init(root: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "swarm.cli", "keys", "init", "--mission", "m1", "--out",
           str(root), "--slots", "4", "--world", "world", *extra]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("slots") / "k"
    res = _init(root)
    assert res.returncode == 0, res.stderr
    assert "4 identity slots in" in res.stdout and "swarm agent --claim" in res.stdout
    return root


def test_slots_are_roster_agents_in_order(keys: Path) -> None:
    assert read_slots(keys) == ["uav1", "uav2", "uav3", "uav4"]
    roster = Roster.load(keys / "roster.json")
    assert {n for n, (r, _) in roster.nodes.items() if r == "agent"} == set(read_slots(keys))
    again = _init(keys, "--if-missing", "--json")  # a compose restart: the same keys kept
    assert again.returncode == 0 and json.loads(again.stdout)["kept"] is True
    other = _init(keys.parent / "k2", "--slot-prefix", "bad/")
    assert other.returncode == 2 and len(other.stderr.strip().splitlines()) == 1


def test_claims_take_free_slots_and_keep_them_across_restarts(keys: Path, tmp_path: Path) -> None:
    claims = tmp_path / "claims"
    a = claim_identity(keys, claims, holder="c-a")
    b = claim_identity(keys, claims, holder="c-b")
    assert (a.id, a.index, a.count, a.kept) == ("uav1", 0, 4, False)
    assert (b.id, b.index) == ("uav2", 1)
    again = claim_identity(keys, claims, holder="c-a")  # the same container, restarted
    assert (again.id, again.kept) == ("uav1", True)
    assert a.bus_config(keys) == keys / "uav1" / "bus.json5"
    with pytest.raises(ClaimError, match=r"identity uav2 is held by 'c-b'") as held:
        claim_identity(keys, claims, holder="c-c", want="uav2")
    assert "\n" not in str(held.value)
    with pytest.raises(ClaimError, match="'uav9' is not one of the 4 slots"):
        claim_identity(keys, claims, holder="c-c", want="uav9")
    claim_identity(keys, claims, holder="c-c")
    claim_identity(keys, claims, holder="c-d")
    with pytest.raises(ClaimError, match="no free identity: all 4 slots"):
        claim_identity(keys, claims, holder="c-e")


def test_concurrent_claims_never_share_an_identity(keys: Path, tmp_path: Path) -> None:
    claims = tmp_path / "claims"
    got: list[str] = []
    errors: list[Exception] = []
    barrier = threading.Barrier(6)

    def claim(i: int) -> None:
        barrier.wait()
        try:
            got.append(claim_identity(keys, claims, holder=f"h{i}").id)
        except ClaimError as exc:
            errors.append(exc)

    threads = [threading.Thread(target=claim, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(got) == ["uav1", "uav2", "uav3", "uav4"] and len(errors) == 2


def test_keys_without_slots_cannot_be_claimed(tmp_path: Path) -> None:
    from swarm.security import init_keys

    init_keys(tmp_path / "k", "m1", {"ground": "ground", "uav1": "agent"}, days=1)
    with pytest.raises(ClaimError, match=r"no slots\.json: make the keys with"):
        claim_identity(tmp_path / "k", tmp_path / "c", holder="x")
