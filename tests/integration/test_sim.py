"""``swarm sim``: ground and agents as real processes over real Zenoh on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_sim_lands_every_measurement_once_and_agents_agree(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--agents", "2", "--steps", "3",
         "--time-scale", "90", "--members", "20", "--order", "1", "--startup", "6",
         "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    rep = json.loads(res.stdout)
    assert rep["exactly_once"] and rep["measurements_stored"] == 6
    assert rep["plan_disagreements"] == 0
    assert rep["estimate_version"] >= 2
    assert rep["ground"]["bad_messages"]["dropped"] == 0
    for name in ("report.json", "report.md", "mission.png", "logs/ground.log"):
        assert (out / name).stat().st_size > 0


def test_sim_bad_input_is_one_line(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", "--steps", "99", "--members", "20",
         "--order", "1", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.startswith("swarm: error: --steps 99") and len(res.stderr.splitlines()) == 1
