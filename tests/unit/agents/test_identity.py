"""``swarm agent --claim`` (an identity from a key folder's slots) and ``--mesh-listen``."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from agents.identity import apply_claim, mesh_endpoint, parse_start_cells
from agents.process import add_arguments, bus_config, settings
from swarm.errors import InputError
from swarm.security import init_keys
from swarm.security.slots import slot_ids, write_slots


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ident") / "k"
    ids = slot_ids(3)
    init_keys(root, "m1", {"ground": "ground", **dict.fromkeys(ids, "agent")}, days=1)
    write_slots(root, "m1", ids)
    return root


def test_a_claim_sets_the_id_keys_data_dir_and_start(keys: Path, tmp_path: Path) -> None:
    claims = str(tmp_path / "claims")
    common = ("--claim", str(keys), "--claims-dir", claims, "--mission", "m1",
              "--data-dir", str(tmp_path / "data" / "{id}"), "--start-cells", "1,2 3,4")  # fmt: skip
    starts = []
    for holder in ("a", "b", "c"):
        args = _args(*common, "--holder", holder)
        apply_claim(args)
        cfg = settings(args, environ={})
        bus = bus_config(args, cfg, environ={})
        assert bus.secure and Path(bus.tls["cert"]) == (keys / cfg.id / "tls.pem").resolve()  # type: ignore[index]
        assert cfg.data_dir == str(tmp_path / "data" / str(cfg.id))
        starts.append((cfg.id, cfg.start_cell))
    # the list of starts repeats when it is shorter than the slots
    assert starts == [("uav1", (1, 2)), ("uav2", (3, 4)), ("uav3", (1, 2))]
    again = _args(*common, "--holder", "b", "--start-cell", "9,9")  # b restarts: uav2 again
    apply_claim(again)
    assert (again.id, again.start_cell) == ("uav2", "9,9")  # a start given wins over the list


def test_a_held_identity_is_a_one_line_error(keys: Path, tmp_path: Path) -> None:
    claims = tmp_path / "claims"
    apply_claim(_args("--claim", str(keys), "--claims-dir", str(claims), "--holder", "first"))
    cmd = [sys.executable, "-m", "swarm.cli", "agent", "--claim", str(keys), "--claims-dir",
           str(claims), "--holder", "second", "--id", "uav1", "--mission", "m1"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"swarm: error: identity uav1 is held by 'first' ({claims / 'uav1'}); one identity "
        "flies on one UAV at a time"
    ]


def test_mesh_listen_picks_this_hosts_address() -> None:
    assert mesh_endpoint("tls/localhost:7448") in ("tls/127.0.0.1:7448", "tls/[::1]:7448")
    with pytest.raises(InputError, match=r"none of 192\.0\.2\.250's addresses"):
        mesh_endpoint("tls/192.0.2.250:7448", timeout=0.0)
    with pytest.raises(InputError, match="--mesh-listen endpoint"):
        mesh_endpoint("uav-mesh:7448")


def test_autoconnect_flag_reaches_the_bus_settings() -> None:
    args = _args("--id", "uav1", "--start-cell", "1,1", "--autoconnect")
    assert bus_config(args, settings(args, environ={}), environ={}).autoconnect is True
    plain = _args("--id", "uav1", "--start-cell", "1,1")
    assert bus_config(plain, settings(plain, environ={}), environ={}).autoconnect is False


def test_start_cells_are_checked() -> None:
    assert parse_start_cells("1,2;3,4 5,6") == [(1, 2), (3, 4), (5, 6)]
    for bad in ("", "1,2 x", "1;2"):
        with pytest.raises(InputError, match="--start-cells"):
            parse_start_cells(bad)
