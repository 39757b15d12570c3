"""``swarm sim``: a whole mission on one machine, every role its own OS process.

1. Build the scenario's PCE database, or reuse it from ``--out``.
2. Start the ground station (``swarm ground``) and the world (``swarm
   world``: the hidden truth, the drifters and the mission clock) on free
   loopback ports, and wait until both serve.
3. Start N agents (``swarm agent``). Each is a Zenoh router that listens on
   its own port and connects to the ground only; the ground's gossip tells it
   the other agents' ports and it links to each (``--autoconnect``, a mesh;
   docs/bus.md, "Discovery"). The world listens on nothing and autoconnects
   to nothing: a leaf behind the ground, so it relays nothing. The
   agents take the mission's time from the world's clock: at ``--speedup
   30`` a 90 s planning step takes 3 s of wall time.
4. ``--cut-link AGENT@T1-T2`` routes that agent's ground link through a
   userspace TCP proxy (:class:`~swarm.bus.linkemu.LinkEmulator`) that
   swallows every byte from mission time T1 to T2, so its traffic goes
   through a peer. That agent does not autoconnect: it would dial the
   ground's gossiped loopback port around the cut. Its peers dial it.
5. Wait until every agent has flown its steps, read its drifters and had
   every event acknowledged. Stop the world (it writes its summary), ask the
   ground for its summary so far (SIGUSR1) and write the report, then keep
   the ground and its dashboard up ``--linger`` s.
6. Report, from what the ground stored, the world served and each agent
   wrote as it went (``AGENT/report.json``, else its last words on stdout):
   measurements expected (the steps each agent flew), stored, lost (sent and
   never stored) and not measured (the agent was down); the estimate and its
   interval against the hidden parameters per step; every agent's plan of
   each step compared, solo fallbacks included, and the teams that planned
   it; failed joint plans with agent, step and reason; late drops; coverage
   and distance per UAV; cut links and agents that went silent; with
   ``--baseline random``, the same truth and starts flown by a random policy
   (the offline experiment, :mod:`swarm.app.sensing_experiment`). Artifacts
   in ``--out``: ``report.json``, ``report.md``, ``mission.png``,
   ``uncertainty.png``, ``tracks.geojson``, ``drifters.geojson``, the
   ground's SQLite store and every process's log.

The children run in sessions of their own and die with ``swarm sim``: SIGINT,
SIGTERM or SIGHUP stop them all (the ground and the world write their
summaries), write the report so far (``"interrupted": true``) and exit 130;
a SIGKILL of ``swarm sim`` reaches them through ``PR_SET_PDEATHSIG``.

It exits 0 when every measurement landed exactly once, no joint plan failed,
the agents agreed on every joint plan they made from the same inputs, at most
``--max-late-drops`` of the drops were late and every artifact was written.
It exits 1, with one line saying what went wrong, otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm.app.procs import Children, signals_as_interrupt
from swarm.app.sim_pictures import mission_picture, uncertainty_picture, write_tracks
from swarm.app.sim_report import SILENT_S, build_report, markdown
from swarm.durable import write_json_atomic
from swarm.errors import InputError, SwarmError
from swarm.world.model import hidden_parameters

__all__ = ["add_arguments", "hidden_parameters", "parse_cut", "run"]


class SimError(SwarmError):
    """The mission did not complete (a process failed, or events were lost): exit code 1
    (a runtime error, :func:`swarm.errors.exit_code`)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``swarm sim``."""
    p.add_argument("--agents", type=int, default=3)
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="planning steps of 90 s from the scenario's sensing start (default: all it has)",
    )
    p.add_argument(
        "--time-scale", "--speedup", type=float, default=30.0, help="mission s per wall s"
    )
    p.add_argument(
        "--cut-link",
        action="append",
        default=[],
        metavar="AGENT@T1-T2",
        help="cut that agent's ground link from mission time T1 to T2 (s, or with m: minutes)",
    )
    p.add_argument("--baseline", choices=["none", "random", "lawnmower", "max_variance"],
                   default="none", help="also fly a baseline policy on the same world, "
                   "estimator and planning step, offline (swarm experiment sensing)")  # fmt: skip
    p.add_argument("--scenario", default="canyon")
    p.add_argument(
        "--truth-seed", "--seed", type=int, default=0, help="seed of the hidden parameters"
    )
    p.add_argument(
        "--truth",
        choices=("model-error", "same-model"),
        default="model-error",
        help="model-error: the hidden flood is not the ground's model (finer grid, correlated "
        "rain; docs/world.md); same-model: the idealised setting, the model itself",
    )
    p.add_argument("--members", type=int, default=40)
    p.add_argument("--order", type=int, default=2)
    p.add_argument(
        "--reduced", action="store_true",
        help="serve the agents the reduced database (drifter water only, quantised; "
        "docs/scale.md) instead of the dense one",
    )  # fmt: skip
    p.add_argument("--mission", default="sim")
    p.add_argument("--out", default="out/sim", help="report, picture, logs, stores")
    p.add_argument("--startup", type=float, default=10.0, help="s from launch to step 0")
    p.add_argument(
        "--dashboard", default="127.0.0.1:8080", metavar="HOST:PORT",
        help="the ground's web dashboard (default: port 8080, or a free one when it is taken; "
        "'off': none)",
    )  # fmt: skip
    p.add_argument("--basemap", default=None, metavar="FILE",
                   help="offline basemap of the dashboard (PMTiles or MBTiles; swarm ground)")  # fmt: skip
    p.add_argument("--linger", type=float, default=0.0, metavar="S",
                   help="keep the ground and its dashboard up S seconds after the mission")  # fmt: skip
    p.add_argument(
        "--insecure", action="store_true",
        help="plain TCP links and unsigned payloads (debugging only; the default is mutual TLS "
        "and signed payloads with keys made for the run in OUT/keys)",
    )  # fmt: skip
    p.add_argument(
        "--certify", choices=("auto", "cvxpy", "fw", "off"), default="auto",
        help="how the agents certify plans not proven optimal: cvxpy's SDP, Frank-Wolfe on the "
        "same relaxation, or not (auto: cvxpy up to x5 speed-up, fw above, where the SDP "
        "would not keep up with the clock)",
    )  # fmt: skip
    p.add_argument(
        "--max-late-drops", type=float, default=0.25, metavar="FRACTION",
        help="fail when more than this fraction of the drops were late (not at the planned "
        "cell in time: the vehicles did not fly the plans; default 0.25)",
    )  # fmt: skip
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


def _read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object from a file written atomically (None when absent or not an object)."""
    try:
        got = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return got if isinstance(got, dict) else None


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


def _starts(
    db_path: Path, j: int, first: int, radius: float, draft_m: float = 0.05
) -> list[tuple[int, int]]:
    """Start cells: the largest prior velocity variance at the first step, where the prior
    mean depth floats a drifter (else anywhere), one reach radius apart."""
    from swarm.pce.database import read_database
    from swarm.sensing.reachable import spread_starts

    db = read_database(db_path)
    c = (
        db.coef["vx"].astype(np.float64)[1:, first] ** 2
        + db.coef["vy"].astype(np.float64)[1:, first] ** 2
    )
    var = c.sum(axis=0)
    if "depth" in db.coef:
        wet = db.coef["depth"][0, first] >= draft_m
        if wet.sum() >= j:
            var = np.where(wet, var, 0.0)
    cells = spread_starts(var, j, radius, db.grid.spacing)
    return [(int(r), int(cc)) for r, cc in cells]


def parse_cut(text: str) -> tuple[str, float, float]:
    """``uav2@300-600`` (mission s) or ``uav2@5m-10m`` -> ("uav2", 300.0, 600.0)."""

    def secs(v: str) -> float:
        v = v.strip()
        return float(v[:-1]) * 60.0 if v.endswith("m") else float(v)

    try:
        agent, span = text.split("@", 1)
        t1, t2 = (secs(v) for v in span.split("-", 1))
    except ValueError:
        raise InputError(f"--cut-link {text!r}: expected AGENT@T1-T2, e.g. uav2@300-600") from None
    if not agent or not 0 <= t1 < t2:
        raise InputError(f"--cut-link {text!r}: need an agent and 0 <= T1 < T2")
    return agent, t1, t2


class _Monitor:
    """A read-only node behind the ground: the agents' states, the estimate and the clock."""

    def __init__(
        self, mission: str, ground_port: int, epoch: float, time_scale: float,
        *, proto: str = "tcp", bus_config: Path | None = None,
    ) -> None:  # fmt: skip
        from swarm.bus.config import BusConfig
        from swarm.bus.keys import agents_selector, clock_key, estimate_announce_key, estimate_key
        from swarm.bus.node import BusNode

        cfg = BusConfig.from_args([], [f"{proto}/127.0.0.1:{ground_port}"], bus_config, environ={})
        self.node = BusNode(cfg, mission=mission, node_id="sim-monitor", role="monitor")
        self.states: dict[str, Any] = {}
        self.version = 0
        #: the mission clock now (the world slows it down when the agents fall behind)
        self.epoch, self.time_scale = float(epoch), float(time_scale)
        self.changes: list[float] = []
        self.last_seen: dict[str, float] = {}
        self._silences: list[dict[str, Any]] = []
        self.node.subscribe(agents_selector(mission, "state"), self._state, reliable=False)
        self.node.subscribe(estimate_key(mission), self._estimate)
        self.node.subscribe(estimate_announce_key(mission), self._estimate)  # chunked ones
        self.node.subscribe(clock_key(mission), self._clock)

    def _state(self, _key: str, msg: Any) -> None:
        now = time.time()
        last = self.last_seen.get(msg.agent)
        if last is not None and now - last > SILENT_S:
            self._silences.append({"agent": msg.agent, "from_s": round(self.mission_s(last), 1),
                                   "to_s": round(self.mission_s(now), 1)})  # fmt: skip
        self.last_seen[msg.agent] = now
        self.states[msg.agent] = msg

    def note_end(self, now: float, finished: set[str] | None = None) -> None:
        """The mission is over: an agent silent since before ``now`` that did not finish
        (``finished``: those that exited 0) stays silent to the end."""
        for a, last in sorted(self.last_seen.items()):
            if now - last > SILENT_S and a not in (finished or set()):
                self._silences.append({"agent": a, "from_s": round(self.mission_s(last), 1),
                                       "to_s": None})  # fmt: skip

    def silences(self) -> list[dict[str, Any]]:
        """Every gap of over SILENT_S s in an agent's state (from, to: mission s; to None:
        to the end), whatever the cause: a cut link, a dead or frozen process."""
        return list(self._silences)

    def _estimate(self, _key: str, msg: Any) -> None:
        self.version = max(self.version, int(msg.version))

    def _clock(self, _key: str, msg: Any) -> None:
        if msg.time_scale > 0 and (msg.epoch, msg.time_scale) != (self.epoch, self.time_scale):
            self.epoch, self.time_scale = float(msg.epoch), float(msg.time_scale)
            self.changes.append(self.time_scale)

    def mission_s(self, now: float) -> float:
        return (now - self.epoch) * self.time_scale

    def line(self) -> str:
        links = " ".join(
            f"{a}:{st.link[0]}{st.queue_depth or ''}" for a, st in sorted(self.states.items())
        )
        return f"estimate v{self.version} | x{self.time_scale:g} | {links}"

    def close(self) -> None:
        self.node.close()


def _world_epoch(path: Path) -> float:
    """The epoch the world announced in its ready line ("... mission time 0 at <unix>, ...")."""
    m = re.search(r"mission time 0 at ([0-9.]+)", path.read_text(errors="replace"))
    if m is None:
        raise SimError(f"the world did not announce its clock (see {path})")
    return float(m.group(1))


def _say(progress: bool, text: str) -> None:
    if progress:
        from tqdm import tqdm

        tqdm.write(text, file=sys.stderr)


def _security(args: argparse.Namespace, out: Path, ids: list[str]) -> tuple[str, Any]:
    """(endpoint protocol, node -> its ``--bus-config`` flags): fresh mission keys in
    OUT/keys, or plain TCP with ``--insecure`` (said loudly)."""
    if args.insecure:
        print("swarm sim: WARNING: --insecure: plain TCP links and unsigned payloads; anyone on "
              "this machine can join the mission and forge its data", file=sys.stderr)  # fmt: skip
        return "tcp", lambda node: []
    import shutil

    from swarm.security import init_keys

    keys = out / "keys"
    shutil.rmtree(keys, ignore_errors=True)  # a run's keys are the run's own
    nodes = {"ground": "ground", "world": "world", "sim-monitor": "monitor"}
    nodes.update(dict.fromkeys(ids, "agent"))
    init_keys(keys, args.mission, nodes, days=2)
    return "tls", lambda node: ["--bus-config", str(keys / node / "bus.json5")]


def _dashboard_address(text: str) -> str:
    """``--dashboard`` for the ground: the default port when free, else any free port."""
    if text.lower() in ("off", "none", ""):
        return "off"
    from ground_station.dashboard import parse_listen

    host, port = parse_listen(text)
    if text != "127.0.0.1:8080":
        return f"{host}:{port}"  # asked for: the ground fails loudly when it is taken
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sk:
        try:
            sk.bind((host, port))
        except OSError:
            return f"{host}:0"
    return f"{host}:{port}"


def _dashboard_url(out_file: Path) -> str | None:
    for line in out_file.read_text(errors="replace").splitlines():
        if ": dashboard http" in line:
            return line.split(": dashboard ", 1)[1].split(" ", 1)[0]
    return None


class _Mission:
    """One run of ``swarm sim``: its settings, its children and what they recorded."""

    def __init__(self, args: argparse.Namespace) -> None:
        from swarm.app.args import check_out_dir
        from swarm.flood.scenario import load_scenario

        self.args = args
        self.scenario = load_scenario(args.scenario)
        n_steps_db = round(self.scenario.duration_s / self.scenario.output_dt_s)
        # sensing starts when the scenario says the flood exists (canyon: 22.5 min)
        self.first = self.scenario.sensing_first_step
        self.steps = n_steps_db - self.first if args.steps is None else int(args.steps)
        if args.agents < 1 or self.steps < 1 or not args.time_scale > 0:
            raise InputError("--agents and --steps must be >= 1, --time-scale > 0")
        if self.first + self.steps > n_steps_db:
            raise InputError(
                f"--steps {self.steps}: the scenario has {n_steps_db - self.first} steps after "
                f"its sensing start at {self.scenario.sensing_start_s:g} s"
            )
        self.ids = [f"uav{i + 1}" for i in range(args.agents)]
        self.cuts = [parse_cut(c) for c in args.cut_link]
        for agent, _, _ in self.cuts:
            if agent not in self.ids:
                raise InputError(
                    f"--cut-link {agent}: no such agent (agents are {', '.join(self.ids)})"
                )
        if not args.max_late_drops >= 0:
            raise InputError(f"--max-late-drops {args.max_late_drops}: must be >= 0")
        if args.basemap is not None:  # a bad file stops the run here, not in the ground
            from ground_station.dashboard import open_basemap

            open_basemap(args.basemap).close()
        from agents.planning import resolve_certify

        self.certify = resolve_certify(args.certify, args.time_scale)
        self.out = check_out_dir(args.out)
        self.logs = self.out / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.progress = not args.no_progress and not args.json
        self.db_path = self.out / f"pce-{self.scenario.name}-o{args.order}-m{args.members}.h5"
        self.reduced_path = self.db_path.with_name(self.db_path.stem + "-reduced.h5")
        # the per-machine settings of the environment are not this mission's: its children
        # get every setting by flag, and none from there
        from agents.config import AGENT_ENV
        from swarm.bus.config import ENV

        mine = {*ENV, *AGENT_ENV, "FLOODSWARM_MISSION", "FLOODSWARM_SCHEDULER"}
        env = {k: v for k, v in os.environ.items() if k not in mine}
        env["SWARM_LOG"] = os.environ.get("SWARM_LOG", "INFO")
        self.children = Children(self.logs, env)
        self.proxies: dict[str, Any] = {}
        self.monitor: _Monitor | None = None
        self.outages: list[dict[str, Any]] = []
        self.starts: list[tuple[int, int]] = []
        self.dash_url: str | None = None
        self.t0 = time.time()

    # ------------------------------------------------------------------ before the children
    def prepare(self) -> None:
        """The database (built once, reused from --out), stale files gone, kernels compiled."""
        from swarm.pce.build import build_database
        from swarm.sensing.warmup import warm_up

        args, out = self.args, self.out
        reduced = self.reduced_path if args.reduced else None
        if not self.db_path.exists() or (reduced is not None and not reduced.exists()):
            if self.progress:
                print(f"swarm sim: building the {self.scenario.name} PCE database",
                      file=sys.stderr)  # fmt: skip
            build_database(
                self.scenario, self.db_path, members=args.members, holdout=10,
                order=args.order, progress=self.progress, reduced=reduced,
            )  # fmt: skip
        for sub in ("ground", "world", *self.ids):
            for stale in ("ground.sqlite", "ground.sqlite-wal", "ground.sqlite-shm",
                          "outbox.sqlite", "outbox.sqlite-wal", "outbox.sqlite-shm",
                          "progress.json", "world.json", "truth.npz", "summary.json",
                          "report.json"):  # fmt: skip
                (out / sub / stale).unlink(missing_ok=True)
        for stale in ("report.json", "report.md"):
            (out / stale).unlink(missing_ok=True)
        if self.progress:
            print("swarm sim: compiling the planners (cached after the first run)",
                  file=sys.stderr)  # fmt: skip
        warm_up()  # the agents then load the kernels from the on-disk cache

    # ------------------------------------------------------------------ the children
    def start(self) -> None:
        """Ground, world, agents (a mesh by gossip), and the monitor behind the ground."""
        from swarm.bus.linkemu import LinkEmulator
        from swarm.sensing.reachable import reach_radius_m

        args, out = self.args, self.out
        ports = _free_ports(args.agents + 1)
        g_port, a_ports = ports[0], ports[1:]
        py = [sys.executable, "-m", "swarm.cli"]
        dash_at = _dashboard_address(args.dashboard)
        token_file = out / "operator-token"
        if dash_at != "off" and not token_file.exists():
            import secrets

            token_file.touch(mode=0o600)
            token_file.write_text(secrets.token_urlsafe(18) + "\n")
        truth = hidden_parameters(args.truth_seed, len(self.scenario.priors))
        proto, bus_cfg = _security(args, out, self.ids)
        self.children.spawn("ground", [
            *py, "ground", "--mission", args.mission, "--listen", f"{proto}/127.0.0.1:{g_port}",
            "--data-dir", str(out / "ground"), "--database", str(self.db_path),
            *(["--agent-database", str(self.reduced_path)] if args.reduced else []),
            "--scenario", args.scenario, "--estimate-period", "0.2",
            "--dashboard", dash_at, "--operator-token-file", str(token_file),
            *(["--basemap", str(Path(args.basemap).resolve())] if args.basemap else []),
            "--sim-truth=" + ",".join(f"{v:.6g}" for v in truth), *bus_cfg("ground"), "--json",
        ])  # fmt: skip
        self._wait_ready("ground")
        self.dash_url = _dashboard_url(self.children.out("ground")) if dash_at != "off" else None
        if self.dash_url is not None:
            print(f"swarm sim: dashboard {self.dash_url} (operator token in {token_file})",
                  file=sys.stderr, flush=True)  # fmt: skip
        self.children.spawn("world", [
            *py, "world", "--mission", args.mission, "--connect", f"{proto}/127.0.0.1:{g_port}", "--scenario", args.scenario,
            "--truth-seed", str(args.truth_seed), "--first-step", str(self.first),
            "--truth", args.truth, "--steps", str(self.steps),
            "--time-scale", repr(args.time_scale),
            "--start-in", repr(args.startup), "--out", str(out / "world"), *bus_cfg("world"),
            "--json",
        ])  # fmt: skip
        self._wait_ready("world")
        epoch = _world_epoch(self.children.out("world"))
        self.starts = _starts(self.db_path, args.agents, self.first, reach_radius_m())
        for agent, _, _ in self.cuts:
            if agent not in self.proxies:
                self.proxies[agent] = LinkEmulator(("127.0.0.1", g_port))
        for i, aid in enumerate(self.ids):
            port = self.proxies[aid].port if aid in self.proxies else g_port
            cmd = [*py, "agent", "--id", aid, "--mission", args.mission, "--certify", self.certify,
                   "--listen", f"{proto}/127.0.0.1:{a_ports[i]}", "--data-dir", str(out / aid),
                   "--start-cell", "{},{}".format(*self.starts[i]), "--json",
                   "--connect", f"{proto}/127.0.0.1:{port}"]  # fmt: skip
            if aid not in self.proxies:  # (a cut agent is dialled by its peers: module doc)
                cmd.append("--autoconnect")
            # (no --timeout: the world may slow the mission down)
            self.children.spawn(aid, cmd + bus_cfg(aid))
        self.monitor = _Monitor(
            args.mission, g_port, epoch, args.time_scale, proto=proto,
            bus_config=None if args.insecure else out / "keys" / "sim-monitor" / "bus.json5",
        )  # fmt: skip

    def _wait_ready(self, name: str) -> None:
        _wait_for(self.children.out(name), "ready", self.children.procs[name], 120.0)

    def watch(self) -> None:
        """Follow the mission until every agent has exited; cut and restore links on time."""
        from tqdm import tqdm

        mon = self.monitor
        assert mon is not None
        progress, step_s = self.progress, self.scenario.output_dt_s
        bar = tqdm(total=self.steps, desc="mission steps", unit="step", disable=not progress)
        seen_changes = 0
        while time.time() < mon.epoch + self.steps * step_s / mon.time_scale + 90:
            tau = mon.mission_s(time.time())
            if len(mon.changes) > seen_changes:
                seen_changes = len(mon.changes)
                _say(progress, f"swarm sim: the agents fell behind the clock; the world slowed "
                               f"the mission to x{mon.time_scale:g} at {tau:.0f} s")  # fmt: skip
            self._cut_links(tau)
            s_now = int(np.clip(np.floor(tau / step_s) + 1, 0, self.steps))
            bar.update(s_now - bar.n)
            bar.set_postfix_str(mon.line(), refresh=False)
            if not any(self.children.running(a) for a in self.ids):
                break
            for role in ("ground", "world"):
                if not self.children.running(role):
                    rc = self.children.returncode(role)
                    raise SimError(f"the {role} exited early ({rc})")
            time.sleep(0.1)
        mon.note_end(time.time(), {a for a in self.ids if self.children.returncode(a) == 0})
        bar.update(self.steps - bar.n)
        bar.close()
        for a in self.ids:
            if self.children.running(a):
                raise SimError(f"{a} did not finish in time (see {self.children.log(a)})")

    def _cut_links(self, tau: float) -> None:
        for agent, t1, t2 in self.cuts:
            link = self.proxies[agent]
            if t1 <= tau < t2 and not link.is_cut:
                link.cut()
                self.outages.append({"agent": agent, "cut_s": round(tau, 1)})
                _say(self.progress, f"swarm sim: cut {agent}'s ground link at {tau:.0f} s")
            elif tau >= t2 and link.is_cut:
                link.restore()
                for o in self.outages:
                    if o["agent"] == agent and "restored_s" not in o:
                        o["restored_s"] = round(tau, 1)
                _say(self.progress, f"swarm sim: restored {agent}'s ground link at {tau:.0f} s")

    def ground_snapshot(self, timeout: float = 60.0) -> dict[str, Any]:
        """The ground's summary now (SIGUSR1: it writes DATA/summary.json), the ground still up."""
        path = self.out / "ground" / "summary.json"
        asked = time.time()
        self.children.signal("ground", signal.SIGUSR1)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = _read_json(path)
            if got is not None and float(got.get("written_at", 0.0)) >= asked:
                return got
            if not self.children.running("ground"):
                break
            time.sleep(0.05)
        raise SimError(f"the ground wrote no summary within {timeout:.0f} s (see {path})")

    def stop(self) -> None:
        """Monitor closed, ground and world stopped (their summaries written), nothing left."""
        try:
            if self.monitor is not None:
                self.monitor.close()
                self.monitor = None
        finally:
            self.children.stop([n for n in ("world", "ground") if n in self.children.procs])
            self.children.kill_all()
            for link in self.proxies.values():
                link.close()

    # ------------------------------------------------------------------ what they recorded
    def records(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, dict[str, Any]]]:
        """(ground, world, agent -> report): files written as they went, else last stdout."""
        ground = _read_json(self.out / "ground" / "summary.json") or _last_json(
            self.children.out("ground")
        ) or {}  # fmt: skip
        world = _last_json(self.children.out("world")) or _read_json(
            self.out / "world" / "world.json"
        ) or {}  # fmt: skip
        agents = {a: self._agent_record(a) for a in self.ids}
        return ground, world, agents

    def _agent_record(self, a: str) -> dict[str, Any]:
        """The agent's report as it wrote it (typed, checked), else its last stdout JSON."""
        from agents.report import ReportError, read_report

        path = self.out / a / "report.json"
        try:
            rep = read_report(path)
        except ReportError as exc:
            if path.exists():
                _say(True, f"swarm sim: {a}'s report is unreadable ({exc}); using its stdout")
            return _last_json(self.children.out(a)) or {}
        return {**rep.to_dict(), **rep.summary()}

    def report(self, ground: dict[str, Any], world: dict[str, Any],
               agents: dict[str, dict[str, Any]], *, interrupted: bool) -> dict[str, Any]:  # fmt: skip
        """The report, written to report.json and report.md (pictures and tracks beside)."""
        args, out = self.args, self.out
        wall = time.time() - self.t0
        silences = self.monitor.silences() if self.monitor is not None else []
        finished = {a for a in self.ids if self.children.returncode(a) == 0}
        report = build_report(args, self.scenario, self.steps, self.first, ground, world, agents,
                              self.outages, wall, out, silences=silences, finished=finished)  # fmt: skip
        report["interrupted"] = interrupted
        report["certify"] = self.certify
        bad = (ground.get("bad_messages") or {}).get("by_reason") or {}
        report["security"] = {
            "secure": not args.insecure, "links": "tcp" if args.insecure else "mutual TLS",
            "signed_payloads": not args.insecure, "ground_dropped": bad,
        }  # fmt: skip
        if args.baseline != "none" and not interrupted:
            report["baseline"] = _baseline(args, self.db_path, self.steps, self.first,
                                           self.starts, report["param_truth"])  # fmt: skip
        failed: list[str] = []
        for what, make in (
            ("tracks.geojson", lambda: write_tracks(agents, out, self.db_path)),
            (
                "mission.png",
                lambda: mission_picture(self.db_path, ground, out, self.first, self.steps, agents),
            ),
            ("uncertainty.png", lambda: uncertainty_picture(report, out)),
        ):
            try:
                make()
            except (SwarmError, OSError, ValueError, KeyError) as exc:
                failed.append(f"{what}: {exc}")
        report["artifacts_failed"] = failed
        write_json_atomic(out / "report.json", report)
        (out / "report.md").write_text(markdown(report))
        return report

    def linger(self) -> None:
        """Keep the ground and its dashboard up ``--linger`` s (Ctrl-C ends it early)."""
        if self.args.linger > 0 and self.dash_url is not None:
            _say(True, f"swarm sim: mission over; the dashboard stays up {self.args.linger:g} s "
                       "(Ctrl-C ends it)")  # fmt: skip
            try:
                time.sleep(self.args.linger)
            except KeyboardInterrupt:
                _say(True, "swarm sim: linger ended")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the mission; return the report (raises SimError when it failed).

    SIGINT, SIGTERM and SIGHUP stop every child (the ground and the world write
    their summaries), write the report so far (``"interrupted": true``) and end
    in ``KeyboardInterrupt``; the report is written before ``--linger``.
    """
    m = _Mission(args)
    m.prepare()
    with signals_as_interrupt():
        try:
            m.start()
            m.watch()
            m.children.stop(["world"])  # its drifters and summary written
            ground = m.ground_snapshot()
            _, world, agents = m.records()
            report = m.report(ground, world, agents, interrupted=False)
            m.linger()
        except KeyboardInterrupt:
            m.stop()
            ground, world, agents = m.records()
            m.report(ground, world, agents, interrupted=True)
            print(f"swarm sim: interrupted; the report so far is in {m.out / 'report.json'}",
                  file=sys.stderr)  # fmt: skip
            raise
        finally:
            m.stop()
    if not args.json:
        print(markdown(report), end="")
    _check(m, report)
    return report


def _check(m: _Mission, report: dict[str, Any]) -> None:
    """Exit 1 (SimError, one line) on anything that failed; say what only degraded."""
    args = m.args
    crashed = {a: m.children.returncode(a) for a in m.ids if m.children.returncode(a)}
    if crashed:  # name the agent and its last words before counting what it did not deliver
        a, rc = next(iter(sorted(crashed.items())))
        log_path = m.children.log(a)
        text = log_path.read_text(errors="replace") if log_path.exists() else ""
        tail = text.strip().splitlines()[-1:]
        raise SimError(
            f"{', '.join(sorted(crashed))} exited early: {a} with {rc}: {' '.join(tail)} "
            f"(see {log_path})"
        )
    if report["planning_failures"]:
        f = report["planning_failures"][0]
        more = len(report["planning_failures"]) - 1
        raise SimError(
            f"{f['agent']}: the joint plan of step {f['step']} failed: {f['reason']}"
            + (f" (and {more} more; see report.json)" if more else "")
        )
    if report["failed_steps"]:
        f = report["failed_steps"][0]
        raise SimError(f"{f['agent']}: step {f['step']} failed: {f['reason']} ({f['detail']})")
    if not report["exactly_once"]:
        missing = report["missing"]
        raise SimError(
            f"{report['measurements_stored']} of {report['measurements_expected']} measurements "
            "landed" + (f" (missing {missing[:3]})" if missing else " (duplicates)")
        )
    if report["plan_disagreements_same_inputs"]:
        raise SimError(
            f"agents disagreed on {report['plan_disagreements_same_inputs']} joint plans "
            "made from the same inputs"
        )
    late, flown = report["late_drops"], report["drops_stored"]
    if flown and late > args.max_late_drops * flown:
        raise SimError(
            f"{late} of {flown} drops were late (not at the planned cell in time; allowed: "
            f"{args.max_late_drops:.0%}): the vehicles did not fly the plan"
        )
    if report["artifacts_failed"]:
        raise SimError(f"not written: {'; '.join(report['artifacts_failed'])}")
    if report["plan_disagreements"]:  # late data: a degraded mission, said, not an error
        _say(True, f"swarm sim: {report['plan_disagreements']} joint plans differed between "
                   "agents that planned from different data (a peer's drop or an estimate "
                   "reached one of them late)")  # fmt: skip
    if report["clock_changes"]:  # a degraded mission, said so in the report: not an error
        _say(True, f"swarm sim: this machine did not keep up with x{args.time_scale:g}: the "
                   f"mission was slowed to x{report['time_scale_final']:g} and "
                   f"{report['steps_not_flown']} agent-steps were not flown")  # fmt: skip


def _baseline(
    args: argparse.Namespace, db_path: Path, steps: int, first: int,
    starts: list[tuple[int, int]], truth: list[float],
) -> dict[str, Any]:  # fmt: skip
    """A baseline policy (and the planner) on the same world, estimator, planning step and
    starts, offline (:mod:`swarm.app.sensing_world`)."""
    from swarm.app.sensing_experiment import SensingConfig, run_experiment
    from swarm.flood.scenario import load_scenario

    dt = load_scenario(args.scenario).output_dt_s
    cfg = SensingConfig(
        scenario=args.scenario, agents=args.agents, steps=steps, seeds=1,
        seed_offset=args.truth_seed, truth=args.truth, methods=("planned", args.baseline),
        database=str(db_path), starts=tuple(starts), sensing_start_s=first * dt, workers=1,
    )  # fmt: skip
    res = run_experiment(cfg, progress=False)
    rec = res["records"][0] if "records" in res else None
    out: dict[str, Any] = {"policy": args.baseline, "offline": True}
    if rec is not None:
        for m, r in rec["methods"].items():
            out[m] = {
                "criterion_per_step": [row.get("criterion") for row in r["per_step"]],
                "rmse_per_step": [row.get("param_rmse") for row in r["per_step"]],
                "posterior_sd_per_step": [row.get("posterior_sd") for row in r["per_step"]],
                "xi_hat": r["xi_hat"],
            }
    out["xi_true_check"] = rec["xi_true"] if rec is not None else None
    out["same_truth"] = bool(rec is not None and np.allclose(rec["xi_true"], truth))
    return out
