"""What one more agent costs: ``swarm sim --agents N`` for growing N, on this machine.

Each run is the real main job (``swarm sim``: ground, world and N agent processes
over secured Zenoh on loopback). From outside it measures:

- the wall time and the CPU seconds of the whole process tree (the children's
  rusage of this script, taken around each run);
- each agent process's peak resident memory (``VmHWM`` from ``/proc``, sampled
  every 0.5 s while the run lasts);
- from ``--json``: measurements expected, stored, lost and stored exactly once;
  steps skipped behind the clock at start (step 0) and later, steps with no
  water in reach (a UAV started far from the flood), late drops; the
  slow-downs of the mission clock.

The cost per agent is the slope of CPU seconds against N (a least-squares line
over the runs), per planning step flown. ``--startup`` grows with N (default
10 s + 2 s per agent) so the start of N processes on 2 cores is not counted as
a step behind the clock; the skips after the start are what the swarm fails
to keep up with.

    python benchmarks/bench_sim_scale.py                 # N = 3, 6, 12; 6 steps
    python benchmarks/bench_sim_scale.py --agents 3 12 --steps 4 --json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _agent_peaks(stop: threading.Event, out: dict[str, float]) -> None:
    """Peak RSS (MiB) of every ``swarm agent --id X`` process, until ``stop``."""
    pat = re.compile(rb"agent\x00--id\x00([^\x00]+)")
    while not stop.is_set():
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                m = pat.search(Path(f"/proc/{pid}/cmdline").read_bytes())
                if m is None:
                    continue
                status = Path(f"/proc/{pid}/status").read_text()
            except OSError:
                continue
            hwm = re.search(r"VmHWM:\s+(\d+) kB", status)
            if hwm is not None:
                aid = m.group(1).decode()
                out[aid] = max(out.get(aid, 0.0), int(hwm.group(1)) / 1024)
        stop.wait(0.5)


def run_one(n: int, steps: int, startup: float, time_scale: float, out: Path) -> dict[str, Any]:
    argv = [sys.executable, "-m", "swarm.cli", "sim", "--agents", str(n), "--steps", str(steps),
            "--startup", repr(startup), "--time-scale", repr(time_scale), "--json",
            "--no-progress", "--dashboard", "off", "--out", str(out)]  # fmt: skip
    peaks: dict[str, float] = {}
    stop = threading.Event()
    sampler = threading.Thread(target=_agent_peaks, args=(stop, peaks), daemon=True)
    sampler.start()
    cpu0, t0 = _cpu_children(), time.monotonic()
    res = subprocess.run(argv, capture_output=True, text=True)
    wall, cpu = time.monotonic() - t0, _cpu_children() - cpu0
    stop.set()
    sampler.join()
    try:
        rep = json.loads(res.stdout)
    except json.JSONDecodeError:
        raise SystemExit(f"swarm sim --agents {n} failed (exit {res.returncode}): "
                         f"{res.stderr.strip().splitlines()[-1:]}") from None  # fmt: skip
    outcomes = [s for r in rep["agent_reports"].values() for s in r["steps"]]
    behind = [s["step"] for s in outcomes if s.get("reason") == "behind_clock"]
    at_start = sum(1 for k in behind if k == 0)
    later = len(behind) - at_start
    no_water = sum(1 for s in outcomes if s.get("reason") == "no_water")
    flown = sum(1 for s in outcomes if s["outcome"] == "flown")
    return {
        "agents": n,
        "exit": res.returncode,
        "wall_s": wall,
        "cpu_s": cpu,
        "startup_s": startup,
        "agent_steps": n * steps,
        "flown": flown,
        "skipped_at_start": at_start,
        "skipped_later": later,
        "no_water": no_water,
        "late_drops": rep["late_drops"],
        "measurements_expected": rep["measurements_expected"],
        "measurements_stored": rep["measurements_stored"],
        "lost": rep["lost_measurements"],
        "exactly_once": rep["exactly_once"],
        "clock_changes": len(rep["clock_changes"]),
        "time_scale_final": rep["time_scale_final"],
        "plan_disagreements": rep["plan_disagreements"],
        "agent_peak_rss_mib": float(np.median(list(peaks.values()))) if peaks else None,
        "param_rmse": rep["param_rmse"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", type=int, nargs="+", default=[3, 6, 12])
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--time-scale", type=float, default=30.0)
    p.add_argument("--startup-per-agent", type=float, default=2.0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-sim-scale-") as tmp:
        for n in args.agents:
            startup = 10.0 + args.startup_per_agent * n
            row = run_one(n, args.steps, startup, args.time_scale, Path(tmp) / f"n{n}")
            rows.append(row)
            if not args.json:
                print(
                    f"N={n:2d}: wall {row['wall_s']:6.1f} s, CPU {row['cpu_s']:6.1f} s, "
                    f"flown {row['flown']}/{row['agent_steps']} (skipped at start "
                    f"{row['skipped_at_start']}, later {row['skipped_later']}; no water in reach "
                    f"{row['no_water']}), late drops {row['late_drops']}, measurements "
                    f"{row['measurements_stored']}/{row['measurements_expected']} stored, "
                    f"lost {row['lost']}, once {row['exactly_once']}, clock slowed "
                    f"{row['clock_changes']}x (x{row['time_scale_final']:g}), agent peak RSS "
                    f"{row['agent_peak_rss_mib'] or float('nan'):.0f} MiB",
                    flush=True,
                )
    ns = np.array([r["agents"] for r in rows], float)
    cpu = np.array([r["cpu_s"] for r in rows])
    slope = fixed = float("nan")
    if len(rows) >= 2:
        slope, fixed = (float(v) for v in np.polyfit(ns, cpu, 1))
    summary = {
        "rows": rows,
        "steps": args.steps,
        "time_scale": args.time_scale,
        "cpu_s_per_agent": slope,
        "cpu_s_fixed": fixed,
        "cpu_s_per_agent_step": slope / args.steps,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"cost per agent: {slope:.1f} CPU s per mission of {args.steps} steps "
            f"({slope / args.steps:.2f} CPU s per agent-step, start-up included), "
            f"fixed {fixed:.1f} CPU s (ground, world, database)"
        )
    return 0 if all(r["lost"] == 0 and r["exactly_once"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
