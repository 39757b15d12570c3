"""``swarm sim``: a whole mission on one machine, every role its own OS process.

1. Build the scenario's PCE database, or reuse it from ``--out``.
2. Start the ground station (``swarm ground``) on a free loopback port, and
   wait until it is serving.
3. Start N agents (``swarm agent``). Each is a Zenoh router that listens on
   its own port and connects to the ground and to every earlier agent (a
   mesh), with a common epoch and a time scale: at ``--time-scale 90``, a
   90 s planning step takes 1 s of wall time.
4. Wait until every agent has flown its steps and had every event
   acknowledged. Then stop the ground with SIGTERM; it prints its summary.
5. Report what landed: measurements stored, once each; the final estimate
   against the hidden parameters of the simulated world; and each step's
   joint plans, which must agree across agents. Write ``report.json``,
   ``report.md``, ``mission.png`` and every process's log in ``--out``.

It exits 0 when every measurement landed exactly once and the agents agreed
on every joint plan. It exits 1, with one line saying what went wrong,
otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import InputError, SwarmError

__all__ = ["add_arguments", "hidden_parameters", "run"]


class SimError(SwarmError):
    """The mission did not complete (a process failed, or events were lost)."""


def hidden_parameters(seed: int, k: int) -> np.ndarray:
    """The simulated world's parameters (prior standard deviations), from ``seed``."""
    return np.clip(np.random.default_rng([seed, 7]).standard_normal(k), -2.5, 2.5)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm sim``."""
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--steps", type=int, default=10, help="planning steps of 90 s")
    p.add_argument(
        "--time-scale", "--speedup", type=float, default=45.0, help="mission s per wall s"
    )
    p.add_argument("--scenario", default="canyon")
    p.add_argument(
        "--truth-seed", "--seed", type=int, default=0, help="seed of the hidden parameters"
    )
    p.add_argument("--members", type=int, default=40)
    p.add_argument("--order", type=int, default=2)
    p.add_argument("--mission", default="sim")
    p.add_argument("--out", default="out/sim", help="report, picture, logs, stores")
    p.add_argument("--startup", type=float, default=8.0, help="s from launch to step 0")
    p.add_argument("--json", action="store_true", help="print one JSON report on stdout")
    p.add_argument("--no-progress", action="store_true")


def _free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _spawn(cmd: list[str], log_dir: Path, name: str) -> tuple[subprocess.Popen[bytes], Path]:
    out = log_dir / f"{name}.out"
    err = log_dir / f"{name}.log"
    env = {**os.environ, "SWARM_LOG": os.environ.get("SWARM_LOG", "INFO")}
    proc = subprocess.Popen(
        cmd, stdout=out.open("wb"), stderr=err.open("wb"), env=env, start_new_session=True
    )
    return proc, out


def _last_json(path: Path) -> dict[str, Any] | None:
    try:
        lines = path.read_text().strip().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if line.startswith("{"):
            try:
                return dict(json.loads(line))
            except ValueError:
                return None
    return None


def _wait_for(path: Path, text: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    end = time.time() + timeout
    while time.time() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            log = path.with_suffix(".log")
            tail = log.read_text(errors="replace").strip().splitlines()[-1:] if log.exists() else []
            raise SimError(f"{path.stem} exited with {proc.returncode}: {' '.join(tail)}")
        time.sleep(0.05)
    raise SimError(
        f"{path.stem} did not start within {timeout:.0f} s (see {path.with_suffix('.log')})"
    )


def _starts(db_path: Path, j: int, first: int, radius: float) -> list[tuple[int, int]]:
    from swarm.pce.database import read_database
    from swarm.sensing.experiment import _default_starts

    db = read_database(db_path)
    c = (
        db.coef["vx"].astype(np.float64)[1:, first] ** 2
        + db.coef["vy"].astype(np.float64)[1:, first] ** 2
    )
    var = c.sum(axis=0)
    cells = _default_starts(var, j, radius, (abs(db.grid.dx_m), abs(db.grid.dy_m)))
    return [(int(r), int(cc)) for r, cc in cells]


def _picture(db_path: Path, ground: dict[str, Any], out: Path, first: int, steps: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm.pce.database import read_database

    db = read_database(db_path)
    xi = np.asarray(ground.get("xi") or np.zeros(len(db.priors)))
    t_last = min(first + steps - 1, db.times_s.size - 1)
    depth = np.maximum(db.pce("depth").evaluate(xi)[t_last], 0.0) if "depth" in db.coef else None
    hx, hy = abs(db.grid.dx_m), abs(db.grid.dy_m)
    ny, nx = db.grid.ny, db.grid.nx
    fig, ax = plt.subplots(figsize=(7, 5.4))
    if depth is not None:
        im = ax.imshow(depth, cmap="Blues", extent=(0, nx * hx, ny * hy, 0))
        fig.colorbar(im, ax=ax, label="estimated depth at the last step, m")
    by_agent: dict[str, list[tuple[int, list[int]]]] = {}
    for d in ground.get("drop_cells", []):
        by_agent.setdefault(d["agent"], []).append((d["step"], d["cell"]))
    for agent, drops in sorted(by_agent.items()):
        pts = np.array([c for _, c in sorted(drops)], dtype=float)
        ax.plot((pts[:, 1] + 0.5) * hx, (pts[:, 0] + 0.5) * hy, "-o", ms=4, lw=1.4, label=agent)
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m (south)")
    ax.set_title("swarm sim: drifter drops on the final estimate")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "mission.png", dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the mission; return the report (raises SimError when it failed)."""
    from swarm.cli import check_out_dir
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import build_database
    from swarm.sensing.reachable import reach_radius_m

    if args.agents < 1 or args.steps < 1 or not args.time_scale > 0:
        raise InputError("--agents and --steps must be >= 1, --time-scale > 0")
    out = check_out_dir(args.out)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(args.scenario)
    n_steps_db = round(scenario.duration_s / scenario.output_dt_s)
    if args.steps > n_steps_db:
        raise InputError(f"--steps {args.steps}: the scenario has {n_steps_db} steps")
    progress = not args.no_progress and not args.json
    db_path = out / f"pce-{scenario.name}-o{args.order}-m{args.members}.h5"
    if not db_path.exists():
        if progress:
            print(f"swarm sim: building the {scenario.name} PCE database", file=sys.stderr)
        build_database(
            scenario, db_path, members=args.members, holdout=10, order=args.order,
            progress=progress,
        )  # fmt: skip
    first = n_steps_db - args.steps
    for sub in ("ground", *(f"uav{i + 1}" for i in range(args.agents))):
        for stale in ("ground.sqlite", "ground.sqlite-wal", "ground.sqlite-shm", "outbox.sqlite",
                      "outbox.sqlite-wal", "outbox.sqlite-shm", "progress.json"):  # fmt: skip
            (out / sub / stale).unlink(missing_ok=True)
    from swarm.sensing.warmup import warm_up

    if progress:
        print("swarm sim: compiling the planners (cached after the first run)", file=sys.stderr)
    warm_up()  # the agents then load the kernels from the on-disk cache
    ports = _free_ports(args.agents + 1)
    py = [sys.executable, "-m", "swarm.cli"]
    procs: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}
    t0 = time.time()
    try:
        procs["ground"] = _spawn(
            [*py, "ground", "--mission", args.mission, "--listen", f"tcp/127.0.0.1:{ports[0]}",
             "--data-dir", str(out / "ground"), "--database", str(db_path),
             "--estimate-period", "0.2", "--json"],
            logs, "ground",
        )  # fmt: skip
        _wait_for(procs["ground"][1], "ready", procs["ground"][0], 120.0)
        radius = reach_radius_m()
        starts = _starts(db_path, args.agents, first, radius)
        epoch = time.time() + args.startup
        step_wall = 90.0 / args.time_scale
        for i in range(args.agents):
            aid = f"uav{i + 1}"
            conn = [f"tcp/127.0.0.1:{ports[0]}"] + [
                f"tcp/127.0.0.1:{ports[j + 1]}" for j in range(i)
            ]
            cmd = [*py, "agent", "--id", aid, "--mission", args.mission,
                   "--listen", f"tcp/127.0.0.1:{ports[i + 1]}",
                   "--data-dir", str(out / aid), "--start-cell", "{},{}".format(*starts[i]),
                   "--epoch", repr(epoch), "--time-scale", repr(args.time_scale),
                   "--first-step", str(first), "--steps", str(args.steps),
                   "--scenario", args.scenario, "--truth-seed", str(args.truth_seed),
                   "--timeout", repr(args.startup + args.steps * step_wall + 60.0), "--json"]  # fmt: skip
            for c in conn:
                cmd += ["--connect", c]
            procs[aid] = _spawn(cmd, logs, aid)
        agents = [a for a in procs if a != "ground"]
        from tqdm import tqdm

        bar = tqdm(total=args.steps, desc="mission steps", unit="step", disable=not progress)
        deadline = epoch + args.steps * step_wall + 90.0
        while time.time() < deadline:
            done = [procs[a][0].poll() is not None for a in agents]
            s = int(np.clip(np.floor((time.time() - epoch) / step_wall) + 1, 0, args.steps))
            bar.update(s - bar.n)
            if all(done):
                break
            if procs["ground"][0].poll() is not None:
                raise SimError(f"the ground station exited early ({procs['ground'][0].returncode})")
            time.sleep(0.1)
        bar.update(args.steps - bar.n)
        bar.close()
        for a in agents:
            if procs[a][0].poll() is None:
                raise SimError(f"{a} did not finish in time (see {logs / (a + '.log')})")
    finally:
        g = procs.get("ground")
        if g is not None and g[0].poll() is None:
            g[0].send_signal(signal.SIGTERM)
            try:
                g[0].wait(timeout=30)
            except subprocess.TimeoutExpired:
                g[0].kill()
        for p, _ in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    wall = time.time() - t0
    ground = _last_json(procs["ground"][1]) or {}
    agent_reports = {a: _last_json(procs[a][1]) or {} for a in procs if a != "ground"}
    expected = sorted(f"{a}-m{s}" for a in agent_reports for s in range(args.steps))
    got = ground.get("measurement_ids", [])
    # joint plans: every agent's plan of a step, for the same team, must agree
    disagreements = 0
    by_step: dict[int, list[tuple[tuple[str, ...], Any]]] = {}
    for rep in agent_reports.values():
        for p in rep.get("plans", []):
            by_step.setdefault(p["step"], []).append((tuple(p["team"]), p["cells"]))
    for plans in by_step.values():
        for team in {t for t, _ in plans}:
            cells = [json.dumps(c) for t, c in plans if t == team]
            disagreements += len(set(cells)) - 1
    truth = hidden_parameters(args.truth_seed, len(scenario.priors))
    xi = np.asarray(ground.get("xi") or np.zeros_like(truth))
    history = ground.get("history", [])
    per_step = []
    for s_i in range(args.steps):
        # the estimate once every measurement of steps 0..s_i was in
        need = args.agents * (s_i + 1)
        h = next((e for e in history if e["n_measurements"] >= need), None)
        per_step.append(h)
    report = {
        "mission": args.mission,
        "param_truth": truth.tolist(),
        "param_estimate": xi.tolist(),
        "param_lower": ground.get("lower"),
        "param_upper": ground.get("upper"),
        "criterion_per_step": [h["criterion"] if h else None for h in per_step],
        "rmse_per_step": [
            float(np.sqrt(np.mean((np.asarray(h["xi"]) - truth) ** 2))) if h else None
            for h in per_step
        ],
        "lost_measurements": len(set(expected) - set(got)),
        "legs": {a: r.get("coverage", {}) for a, r in agent_reports.items()},
        "scenario": scenario.name,
        "agents": args.agents,
        "steps": args.steps,
        "time_scale": args.time_scale,
        "wall_s": wall,
        "measurements_expected": len(expected),
        "measurements_stored": len(got),
        "exactly_once": got == expected,
        "plan_disagreements": disagreements,
        "estimate_version": ground.get("estimate_version"),
        "truth_xi": truth.tolist(),
        "estimate_xi": xi.tolist(),
        "param_rmse": float(np.sqrt(np.mean((xi - truth) ** 2))),
        "prior_rmse": float(np.sqrt(np.mean(truth**2))),
        "ground": {k: v for k, v in ground.items() if k not in ("measurement_ids", "history")},
        "estimates": history,
        "agent_reports": {
            a: {k: v for k, v in r.items() if k != "plans"} for a, r in agent_reports.items()
        },
        "artifacts": [str(out / n) for n in ("report.json", "report.md", "mission.png")]
        + [str(logs)],
    }
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    try:
        _picture(db_path, ground, out, first, args.steps)
    except SwarmError:
        pass
    md = _markdown(report, per_step)
    (out / "report.md").write_text(md)
    if not args.json:
        print(md, end="")
    if not report["exactly_once"]:
        missing = sorted(set(expected) - set(got))
        raise SimError(
            f"{len(got)} of {len(expected)} measurements landed"
            + (f" (missing {missing[:3]})" if missing else " (duplicates)")
        )
    if disagreements:
        raise SimError(f"agents disagreed on {disagreements} joint plans")
    return report


def _markdown(r: dict[str, Any], per_step: list[dict[str, Any] | None]) -> str:
    def vec(v: list[float]) -> str:
        return "[" + ", ".join(f"{x:+.2f}" for x in v) + "]"

    rows = []
    truth = np.asarray(r["param_truth"])
    for i, h in enumerate(per_step):
        if h is None:
            rows.append(f"| {i + 1} | - | - | - | - |")
            continue
        inside = np.all((np.asarray(h["lower"]) <= truth) & (truth <= np.asarray(h["upper"])))
        crit = "n/a" if h["criterion"] is None else f"{h['criterion']:.3g}"
        rows.append(
            f"| {i + 1} | v{h['version']} ({h['n_measurements']}) | {vec(h['xi'])} "
            f"| {r['rmse_per_step'][i]:.3f} | {crit} | {'yes' if inside else 'no'} |"
        )
    table = (
        "\n| step | estimate (measurements) | parameters (prior SD) | RMSE | paper criterion "
        "| truth inside the set-membership box |\n|---|---|---|---|---|---|\n"
        + "\n".join(rows)
        + "\n"
    )
    return (
        f"# swarm sim: {r['agents']} agents x {r['steps']} steps on {r['scenario']}\n\n"
        f"- mission time {r['steps'] * 90 / 60:.1f} min in {r['wall_s']:.1f} s wall "
        f"(time scale {r['time_scale']:g})\n"
        f"- measurements stored: {r['measurements_stored']} of {r['measurements_expected']}"
        f"{' (each exactly once)' if r['exactly_once'] else ''}\n"
        f"- joint plans: {'all agents agreed' if not r['plan_disagreements'] else str(r['plan_disagreements']) + ' disagreements'}\n"
        f"- final estimate v{r['estimate_version']}: parameters (prior SDs) {vec(r['estimate_xi'])}"
        f", truth {vec(r['truth_xi'])}\n"
        f"- parameter RMSE {r['param_rmse']:.3f} prior SD (the prior mean's: {r['prior_rmse']:.3f})\n"
        + "".join(
            f"- {a}: {int(c.get('geodesic_legs', 0))} of {int(c.get('legs', 0))} legs along the "
            f"geodesic, {int(c.get('flooded_cells', 0))} flooded cells inspected in "
            f"{c.get('distance_m', 0) / 1000:.2f} km (straight legs: "
            f"{int(c.get('straight_flooded_cells', 0))} in "
            f"{c.get('straight_distance_m', 0) / 1000:.2f} km)\n"
            for a, c in sorted(r["legs"].items())
            if c
        )
        + f"- artifacts: {', '.join(r['artifacts'])}\n"
        + table
    )
