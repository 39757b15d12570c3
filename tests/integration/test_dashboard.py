"""The dashboard in a real browser against a running ``swarm sim``.

Headless Chromium from Debian's package (``/usr/bin/chromium``) driven by
Playwright; skipped where either is missing. One mission serves every check:
the page loads with no console error, the UAV markers move between two
screenshots, a cut ground link shows as relayed through a named peer, and the
operator's controls need the token, are logged, and hold and resume a UAV.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
]  # fmt: skip

pytestmark = pytest.mark.slow


def _have_browser() -> bool:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return False
    return shutil.which(CHROMIUM) is not None


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A running mission: 12 steps at x30, uav1's ground link cut from 200 s to 600 s."""
    if not _have_browser():
        pytest.skip("needs playwright and Debian's chromium (apt-get install chromium)")
    out = tmp_path_factory.mktemp("dash") / "sim"
    err = out.parent / "sim.err"
    with err.open("wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "swarm.cli", "sim", "--steps", "12", "--speedup", "30",
             "--members", "20", "--order", "1", "--startup", "8", "--cut-link", "uav1@200-600",
             "--dashboard", "127.0.0.1:0", "--linger", "20", "--out", str(out), "--json",
             "--no-progress"],
            stdout=subprocess.PIPE, stderr=fh,
        )  # fmt: skip
    url = None
    end = time.time() + 240
    while url is None and time.time() < end and proc.poll() is None:
        for line in err.read_text(errors="replace").splitlines():
            if line.startswith("swarm sim: dashboard http"):
                url = line.split()[3]
        time.sleep(0.2)
    if url is None:
        proc.kill()
        pytest.fail(f"no dashboard URL from swarm sim: {err.read_text()[-2000:]}")
    try:
        yield {
            "url": url,
            "out": out,
            "proc": proc,
            "token": (out / "operator-token").read_text().strip(),
        }
    finally:
        stdout, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, err.read_text(errors="replace")[-2000:]
        report = json.loads(stdout)
        # the mission itself came through the operator's hold intact
        assert report["exactly_once"] and report["lost_measurements"] == 0


@pytest.fixture(scope="module")
def page(sim: dict[str, Any]) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 800})
        problems: list[str] = []
        pg.on(
            "console",
            lambda m: problems.append(f"{m.type}: {m.text}") if m.type == "error" else None,
        )
        pg.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        pg.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
        pg.problems = problems  # type: ignore[attr-defined]
        pg.goto(sim["url"])
        pg.wait_for_function("window.__dash && window.__dash.stats.updates >= 2", timeout=20_000)
        yield pg
        browser.close()


def _positions(pg: Any) -> dict[str, tuple[float, float]]:
    agents = pg.evaluate("window.__dash.live.agents")
    return {a["id"]: (a["x"], a["y"]) for a in agents if "x" in a}


def test_page_loads_and_markers_move(page: Any, sim: dict[str, Any], tmp_path: Path) -> None:
    # wait until the UAVs fly (mode transit), then two screenshots 2 s apart
    page.wait_for_function(
        "window.__dash.live.agents.filter(a => a.mode === 'transit').length >= 1", timeout=60_000
    )
    shot1 = page.screenshot()
    p1 = _positions(page)
    time.sleep(2.0)
    shot2 = page.screenshot()
    p2 = _positions(page)
    assert shot1 != shot2
    moved = [a for a in p1 if a in p2 and abs(p1[a][0] - p2[a][0]) + abs(p1[a][1] - p2[a][1]) > 5.0]
    assert moved, f"no UAV moved more than 5 m in 2 s: {p1} -> {p2}"
    # updates are pushed at the configured rate (4 Hz): at least 2 Hz seen by the page
    n0 = page.evaluate("window.__dash.stats.updates")
    time.sleep(2.0)
    assert page.evaluate("window.__dash.stats.updates") - n0 >= 4
    assert page.title() == "floodswarm dashboard"
    text = page.inner_text("#uavs")
    assert all(u in text for u in ("uav1", "uav2", "uav3"))
    # the map layers and the parameter charts are there
    layers = page.evaluate("Object.keys(window.__dash.layers)")
    assert {"terrain", "watercourses", "depth"} <= set(layers)
    assert page.locator("#params svg").count() == 4
    assert page.inner_text("#mtime") not in ("", "-")


def test_cut_link_shows_as_relayed(page: Any) -> None:
    page.wait_for_function(
        "[...document.querySelectorAll('#uavs tbody tr')].some("
        "r => r.dataset.id === 'uav1' && r.innerText.includes('relayed via uav'))",
        timeout=60_000,
    )
    row = page.inner_text("#uavs tbody tr[data-id=uav1]")
    assert "relayed via uav2" in row or "relayed via uav3" in row


def test_controls_need_the_token_and_hold_a_uav(page: Any, sim: dict[str, Any]) -> None:
    url = sim["url"] + "api/command"
    body = json.dumps({"action": "hold", "agents": ["uav2"], "operator": "test"}).encode()

    def post(headers: dict[str, str]) -> tuple[int, dict[str, Any]]:
        req = urllib.request.Request(
            url, data=body, headers={"Content-Type": "application/json", **headers}
        )
        try:
            with urllib.request.urlopen(req, timeout=5) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    assert post({})[0] == 401
    assert post({"Authorization": "Bearer wrong-token-123"})[0] == 401
    # through the page, as an operator would: token, then the row's hold button
    page.click("#operator summary")
    page.fill("#optoken", sim["token"])
    page.fill("#opname", "tester")
    page.click("#uavs tbody tr[data-id=uav2] button[data-act=hold]")
    page.wait_for_function(
        "window.__dash.live.agents.some(a => a.id === 'uav2' && a.mode === 'hold')", timeout=20_000
    )
    assert "tester: hold uav2" in page.inner_text("#cmdlog")
    page.click("#uavs tbody tr[data-id=uav2] button[data-act=resume]")
    page.wait_for_function(
        "window.__dash.live.agents.some(a => a.id === 'uav2' && a.mode !== 'hold' && !a.command)",
        timeout=20_000,
    )
    audit = [
        json.loads(x)
        for x in (sim["out"] / "ground" / "operator-commands.jsonl").read_text().splitlines()
    ]
    # the two refused tries are logged (before their body is read), then the two commands
    assert [(e["accepted"], e.get("action")) for e in audit] == [
        (False, None),
        (False, None),
        (True, "hold"),
        (True, "resume"),
    ]
    assert all(e["operator"] == "tester" for e in audit[2:])
    assert page.problems == []  # type: ignore[attr-defined]
