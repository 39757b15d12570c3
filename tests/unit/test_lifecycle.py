"""swarm.lifecycle: SIGTERM as an event, and an orphan's stop, hung or not, bounded."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.lifecycle import OWNER_ENV

# a process that stops on the event (``stop``) or whose stop hangs in its main thread
CHILD = """
import sys, time
from swarm.lifecycle import stop_on_signals
stop = stop_on_signals("child", grace_s=1.0, poll_s=0.1)
print("ready", flush=True)
while not stop.wait(0.05):
    pass
if sys.argv[1] == "hang":
    time.sleep(30)
print("stopped", flush=True)
"""
# an owner that starts CHILD with its pid in the environment, says the child's pid, waits
OWNER = """
import os, subprocess, sys, time
env = {**os.environ, sys.argv[5]: str(os.getpid())}
with open(sys.argv[2], "w") as out, open(sys.argv[3], "w") as err:
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[4]], env=env,
                             stdout=out, stderr=err)
print(child.pid, flush=True)
time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        return "zombie" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def _orphan(tmp_path: Path, mode: str) -> tuple[int, Path, Path]:
    """Start OWNER, wait for its CHILD to be ready, SIGKILL the owner."""
    out, err = tmp_path / "out", tmp_path / "err"
    owner = subprocess.Popen(
        [sys.executable, "-c", OWNER, CHILD, str(out), str(err), mode, OWNER_ENV],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert owner.stdout is not None
    pid = int(owner.stdout.readline())
    end = time.monotonic() + 60
    while "ready" not in out.read_text() and time.monotonic() < end:
        time.sleep(0.05)
    owner.kill()
    owner.communicate(timeout=30)
    return pid, out, err


def _gone_within(pid: int, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while _alive(pid) and time.monotonic() < end:
        time.sleep(0.05)
    return not _alive(pid)


@pytest.mark.parametrize("owned", [False, True])
def test_sigterm_stops_the_loop(owned: bool) -> None:
    env = {k: v for k, v in os.environ.items() if k != OWNER_ENV}
    if owned:
        env[OWNER_ENV] = str(os.getpid())
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, "stop"], env=env, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    time.sleep(0.3)  # an owner alive: the watch does not stop it
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and out == "stopped\n", err


def test_an_orphan_stops_by_itself(tmp_path: Path) -> None:
    pid, out, err = _orphan(tmp_path, "stop")  # no death signal here: the watch must see it
    assert _gone_within(pid, 10), "the orphan kept running"
    assert out.read_text() == "ready\nstopped\n"
    assert "its owner (pid" in err.read_text() and "most recent call first" not in err.read_text()


def test_an_orphans_hung_stop_exits_hard_with_every_threads_stack(tmp_path: Path) -> None:
    pid, out, err = _orphan(tmp_path, "hang")
    assert _gone_within(pid, 10)  # the grace of 1 s, not the hang of 30 s
    assert "stopped" not in out.read_text()
    text = err.read_text()
    assert "its owner (pid" in text and "most recent call first" in text


def test_the_owner_is_not_passed_on_nor_watched_through_a_wrapper() -> None:
    code = (
        "import os; from swarm.lifecycle import OWNER_ENV, stop_on_signals; "
        "stop = stop_on_signals('x', poll_s=0.05); import time; time.sleep(0.3); "
        "print(os.environ.get(OWNER_ENV), stop.is_set())"
    )
    env = {**os.environ, OWNER_ENV: str(os.getpid())}
    direct = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert direct.stdout.split() == ["None", "False"], (
        direct.stderr
    )  # watched, alive, not passed on
    # through a shell: its parent is not the owner it was told of, so it does not watch
    wrapped = subprocess.run(
        ["sh", "-c", f'{sys.executable} -c "{code}"; true'], env=env, capture_output=True, text=True
    )  # fmt: skip
    assert wrapped.stdout.split() == ["None", "False"], wrapped.stderr
    assert "not its owner" in wrapped.stderr
