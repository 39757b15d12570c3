"""Run a set of tests N times in a row and count, per test, how often it passed.

How docs/fault-tests.md's pass counts are measured::

    python tests/repeat.py --times 20 -- tests/integration/test_faults.py
    python tests/repeat.py --times 5 --busy 2 -- tests/integration/test_relay_chain.py

Each run is a fresh ``pytest`` process with a folder of its own (``--keep``/run-N), so
no run's logs are rotated by another's; the folders of runs that passed are removed,
every run's output is kept (``--keep``/run-N.txt: with ``-s``, what the tests printed).
``--busy K`` keeps K processes spinning on the CPU for the whole run (the "two busy
cores" of the issue). One line per run on stderr; the counts as a table, or one JSON
object with ``--json``. Exit 1 when any run failed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

SPIN = "while True: pass"
# a test id has a path or a "::" (a captured log line, "ERROR    agents.agent:agent.py:621 ...",
# names a logger instead)
RESULT = re.compile(
    r"^(PASSED|FAILED|ERROR|SKIPPED)\s+(?:\[\d+\]\s+)?(\S*(?:/|::)\S*?)(?::\s|$|\s)"
)


@contextlib.contextmanager
def busy(k: int) -> Iterator[None]:
    procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(k)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def _default_sigint() -> None:
    """A loop started in the background (``&``, nohup) ignores SIGINT, and so would every
    process of its runs: a test that stops a process with Ctrl-C would wait for ever."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_once(
    args: list[str], folder: Path, timeout_s: float
) -> tuple[int, float, dict[str, str], str]:
    """One pytest run: its exit code (124: past ``timeout_s``), seconds, outcome per test
    id, and its output."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider",
           f"--basetemp={folder}", *args]  # fmt: skip
    t0 = time.monotonic()
    try:
        res = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout_s, preexec_fn=_default_sigint
        )
    except subprocess.TimeoutExpired as exc:
        out = (
            (exc.stdout or b"").decode(errors="replace")
            if isinstance(exc.stdout, bytes)
            else (exc.stdout or "")
        )
        return 124, time.monotonic() - t0, {}, out + f"\nrepeat: past {timeout_s:g} s, killed\n"
    seconds = time.monotonic() - t0
    outcome: dict[str, str] = {}
    for line in res.stdout.splitlines():
        m = RESULT.match(line)
        if m:
            outcome[m.group(2)] = m.group(1)
    return res.returncode, seconds, outcome, res.stdout + res.stderr


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--times", type=int, default=20)
    p.add_argument("--busy", type=int, default=0, help="processes spinning on the CPU")
    p.add_argument("--keep", type=Path, default=Path("/tmp/floodswarm-repeat"))
    p.add_argument("--json", action="store_true")
    p.add_argument("--timeout", type=float, default=3600.0, help="s a run may take")
    p.add_argument("pytest_args", nargs="+", help="after --: what pytest runs")
    a = p.parse_args(argv)
    if a.times < 1 or a.busy < 0:
        p.error("--times must be at least 1 and --busy at least 0")
    a.keep.mkdir(parents=True, exist_ok=True)
    runs = []
    for i in range(1, a.times + 1):
        folder = a.keep / f"run-{i}"
        shutil.rmtree(folder, ignore_errors=True)
        with busy(a.busy):
            rc, seconds, outcome, output = run_once(a.pytest_args, folder, a.timeout)
        failed = sorted(t for t, o in outcome.items() if o in ("FAILED", "ERROR"))
        (a.keep / f"run-{i}.txt").write_text(output)
        if rc == 0:
            shutil.rmtree(folder, ignore_errors=True)
        runs.append({"run": i, "rc": rc, "seconds": round(seconds, 1), "outcome": outcome})
        word = "passed" if rc == 0 else f"FAILED ({', '.join(failed) or f'exit {rc}'})"
        print(f"run {i}/{a.times}: {word} in {seconds:.0f} s", file=sys.stderr, flush=True)
    tests = sorted({t for r in runs for t in r["outcome"]})
    counts = {
        t: {
            o: sum(r["outcome"].get(t) == o for r in runs)
            for o in ("PASSED", "FAILED", "ERROR", "SKIPPED")
        }
        for t in tests
    }
    summary = {
        "args": a.pytest_args, "times": a.times, "busy": a.busy,
        "runs_passed": sum(r["rc"] == 0 for r in runs),
        "median_s": statistics.median(r["seconds"] for r in runs), "tests": counts, "runs": runs,
    }  # fmt: skip
    if a.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['runs_passed']} of {a.times} runs passed (busy {a.busy}),"
              f" median {summary['median_s']:.0f} s a run")  # fmt: skip
        for t, c in counts.items():
            print(f"  {c['PASSED']:>3} passed {c['FAILED'] + c['ERROR']:>3} failed"
                  f" {c['SKIPPED']:>3} skipped  {t}")  # fmt: skip
    return 0 if summary["runs_passed"] == a.times else 1


if __name__ == "__main__":
    sys.exit(main())
