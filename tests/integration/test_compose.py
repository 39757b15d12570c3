"""compose.yaml end to end: the image built without a registry, a mission in containers, a relay.

The image comes from ``docker/build-local.sh``: a Debian base from Debian's packages and the
project from a wheelhouse. The composition (ground, world, and the one ``uav`` service
scaled to six containers) then flies a few steps. Each UAV container claims an identity
slot of the keys volume, and finds the others by the ground's gossip. One UAV's ground link
is cut with ``docker network disconnect`` for a few steps. The composition runs with the
``cluster`` profile (a Dask scheduler and two workers), so the ground builds its database and
calibrates on the workers. The test checks that the six
took six distinct identities and flew, that the ground stores every measurement exactly
once, and that the cut UAV sent events through a peer meanwhile. It supports Compose v2
(``docker compose``) and Debian's v1 (``docker-compose``). It is skipped, with the reason,
where no Docker engine runs.

The two composition tests are marked ``docker``: they run only with
``FLOODSWARM_DOCKER_TESTS=1`` (``.ci/run`` sets it; tests/conftest.py skips them otherwise).
The composition is taken down (``compose down -v``) however the run ends: on a failure,
on Ctrl-C (SIGINT) and on SIGTERM, which the fixture turns into an exception while it runs.
A run killed with SIGKILL cannot clean up; the next run takes down the compositions of
test runs whose process is gone (projects ``fswtest<pid>``).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import pytest

from tests.integration.test_faults import free_ports

pytestmark = pytest.mark.slow
# only the tests that build the image and start containers: the apt-mirror test below is cheap
docker = pytest.mark.docker

ROOT = Path(__file__).resolve().parents[2]
IMAGE = os.environ.get("FLOODSWARM_IMAGE", "floodswarm:test")
STEPS = 8
SPEEDUP = 20.0  # a 90 s step takes 4.5 s: six agents on a shared 2-core machine keep up
UAVS = 6  # docker compose up --scale uav=6
WORKERS = 2  # the `cluster` profile's Dask workers: --scale worker=2
# the scheduler's finished tasks by task name (those that reached memory: state_counts counts
# every state a task passed through), and its workers, asked inside its container
_TASKS = (
    "import json; from distributed import Client; c = Client('tcp://127.0.0.1:8786', timeout=10);"
    " t = c.run_on_scheduler(lambda dask_scheduler: {k: int(p.state_counts.get('memory', 0))"
    " for k, p in dask_scheduler.task_prefixes.items()});"
    " print(json.dumps({'tasks': t, 'workers': len(c.scheduler_info()['workers'])}))"
)
AGENTS = tuple(f"uav{i}" for i in range(1, UAVS + 1))
CUT = "uav3"  # the identity whose container's ground link is cut


def _run(cmd: list[str], timeout: float = 120, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


def _run_group(cmd: list[str], timeout: float, **kw: Any) -> subprocess.CompletedProcess[str]:
    """``_run`` in a process group of its own, killed whole if the wait is interrupted.

    A terminal's Ctrl-C then reaches only pytest, which cleans up in order, and an
    interrupted build or ``compose up`` leaves no docker client running behind it.
    """
    with subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, **kw,
    ) as proc:  # fmt: skip
        try:
            out, err = proc.communicate(timeout=timeout)
        except BaseException:  # a timeout, KeyboardInterrupt, or SIGTERM turned into one
            for sig in (signal.SIGTERM, signal.SIGKILL):
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, sig)
                try:
                    proc.wait(timeout=10)
                    break
                except subprocess.TimeoutExpired:
                    continue
            raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that pytest stops the session and runs every teardown."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While the composition is up, SIGTERM raises instead of killing the process outright."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def raise_terminated(signum: int, frame: FrameType | None) -> None:
        raise _Terminated(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM wait until the block is done (the cleanup), then raise."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def remember(signum: int, frame: FrameType | None) -> None:
        got.append(signum)

    previous = {sig: signal.signal(sig, remember) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if got:
        raise _Terminated(f"signal {got[0]} during the cleanup")


def _compose_tool() -> list[str] | None:
    if shutil.which("docker") and _run(["docker", "compose", "version"]).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


def _skip_reason() -> str | None:
    if shutil.which("docker") is None:
        return "no docker client installed"
    info = _run(["docker", "info", "--format", "{{.ServerVersion}}"])
    if info.returncode != 0:
        return f"no Docker engine runs here ({info.stderr.strip().splitlines()[-1:]})"
    if _compose_tool() is None:
        return "neither `docker compose` (v2) nor `docker-compose` (v1) is installed"
    base = os.environ.get("FLOODSWARM_BASE", "floodswarm-base:bookworm")
    have_base = _run(["docker", "image", "inspect", base]).returncode == 0
    if not have_base and shutil.which("debootstrap") is None:
        return "debootstrap is not installed, so no base image can be built without a registry"
    return None


class Composition:
    def __init__(self, project: str, env: dict[str, str]) -> None:
        self.tool = _compose_tool() or []
        self.project = project
        self.env = env

    def compose(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        cmd = [*self.tool, "-p", self.project, "-f", str(ROOT / "compose.yaml"), *args]
        return _run_group(cmd, timeout=timeout, env=self.env, cwd=ROOT)

    def down(self) -> None:
        """Remove the containers, networks and volumes, even while being interrupted."""
        with _signals_deferred():
            down = self.compose("down", "-v", "--remove-orphans", timeout=300)
            if down.returncode != 0:
                print(f"--- {self.project}: compose down failed:\n{down.stderr[-2000:]}")

    def container(self, service: str) -> str:
        cid = self.compose("ps", "-q", service).stdout.strip()
        assert cid and "\n" not in cid, f"not one container for {service}: {cid!r}"
        return cid

    def containers(self, service: str) -> list[str]:
        return self.compose("ps", "-q", service).stdout.split()

    def identities(self) -> dict[str, str]:
        """Agent id -> the ``uav`` container that claimed it (its ``ready`` line)."""
        got: dict[str, str] = {}
        for cid in self.containers("uav"):
            m = re.search(r"^agent (\S+): ready$", self.logs(cid), re.M)
            if m:
                assert m.group(1) not in got, f"{m.group(1)} claimed twice"
                got[m.group(1)] = cid
        return got

    def logs(self, service_or_container: str) -> str:
        cid = service_or_container
        if service_or_container in ("keys", "ground", "world"):
            cid = self.container(service_or_container)
        out = _run(["docker", "logs", cid])
        return out.stdout + out.stderr

    def state(self, cid: str) -> tuple[str, int]:
        out = _run(["docker", "inspect", "-f", "{{.State.Status}} {{.State.ExitCode}}", cid])
        status, code = out.stdout.split()
        return status, int(code)

    def network(self, name: str) -> str:
        out = _run(
            ["docker", "network", "ls", "-q",
             "--filter", f"label=com.docker.compose.project={self.project}",
             "--filter", f"label=com.docker.compose.network={name}"]
        )  # fmt: skip
        nid = out.stdout.strip()
        assert nid, f"no network {name} of {self.project}"
        return nid


def _summary(text: str) -> dict[str, Any]:
    """The last JSON object a process printed (its --json summary on exit)."""
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                continue
    raise AssertionError(f"no JSON summary in:\n{text[-2000:]}")


def _wait(pred: Any, timeout: float, what: str, comp: Composition) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(1.0)
    names = ("ground", "world", *comp.containers("uav"))
    tails = "\n".join(f"--- {s}\n{comp.logs(s)[-1500:]}" for s in names)
    raise AssertionError(f"{what}: not within {timeout:.0f} s\n{tails}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def _down_leftovers() -> None:
    """Take down the compositions of earlier test runs that were killed (SIGKILL)."""
    out = _run(
        ["docker", "ps", "-a", "--filter", "label=com.docker.compose.project",
         "--format", '{{.Label "com.docker.compose.project"}}']
    )  # fmt: skip
    for project in sorted(set(out.stdout.split())):
        m = re.fullmatch(r"fswtest(\d+)", project)
        if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            print(f"--- taking down {project}, left by a test run that was killed")
            Composition(project, dict(os.environ)).down()


@pytest.fixture(scope="module")
def composition() -> Iterator[dict[str, Any]]:
    reason = _skip_reason()
    if reason is not None:
        pytest.skip(reason)
    with _sigterm_raises():
        yield from _composition()


def _composition() -> Iterator[dict[str, Any]]:
    _down_leftovers()
    built = _run_group(
        [str(ROOT / "docker" / "build-local.sh")], timeout=1500,
        env={**os.environ, "PYTHON": sys.executable, "FLOODSWARM_IMAGE": IMAGE},
    )  # fmt: skip
    assert built.returncode == 0, f"docker/build-local.sh failed:\n{built.stdout}\n{built.stderr}"
    port, dash_port = free_ports(2)
    env = {
        **os.environ, "FLOODSWARM_IMAGE": IMAGE, "STEPS": str(STEPS), "SPEEDUP": str(SPEEDUP),
        "START_IN": "60", "GROUND_PORT": str(port), "SEED": "1", "DASHBOARD_PORT": str(dash_port),
        # the `cluster` profile: the ground's ensemble and re-fits on two Dask workers
        "COMPOSE_PROFILES": "cluster", "SCHEDULER": "tcp://scheduler:8786",
    }  # fmt: skip
    comp = Composition(f"fswtest{os.getpid()}", env)
    try:  # from here on, whatever happens, the composition is taken down
        up = comp.compose(
            "up", "-d", "--no-build", "--scale", f"uav={UAVS}", "--scale", f"worker={WORKERS}",
            timeout=600,
        )  # fmt: skip
        assert up.returncode == 0, up.stderr
        # each container claims an identity slot of the keys volume: six distinct ones
        _wait(lambda: len(comp.identities()) == UAVS, 300, f"{UAVS} identities claimed", comp)
        ids = comp.identities()
        assert sorted(ids) == sorted(AGENTS) and len(set(ids.values())) == UAVS, ids
        cut_at = ids[CUT]
        # the mission starts: the UAV to be cut drops its first drifter
        _wait(lambda: f"dropped {CUT}-s0" in comp.logs(cut_at), 300, f"{CUT}'s first drop", comp)
        # the ground's dashboard is published on the host, read-only (no token set)
        import urllib.request

        with urllib.request.urlopen(f"http://127.0.0.1:{dash_port}/api/snapshot", timeout=10) as r:
            snap = json.loads(r.read())
        assert snap["controls"] is False
        assert {a["id"] for a in snap["live"]["agents"]} == set(AGENTS)
        ground_link = comp.network("ground-link")
        cut = _run(["docker", "network", "disconnect", ground_link, cut_at])
        assert cut.returncode == 0, cut.stderr
        t_cut = time.monotonic()
        # three steps later it has dropped and measured with no ground link of its own
        _wait(lambda: f"dropped {CUT}-s3" in comp.logs(cut_at), 120, f"{CUT} flying on", comp)
        back = _run(["docker", "network", "connect", ground_link, cut_at])
        assert back.returncode == 0, back.stderr
        cut_s = time.monotonic() - t_cut
        done = lambda: all(comp.state(c)[0] == "exited" for c in ids.values())  # noqa: E731
        _wait(done, 300, "agents done", comp)
        agents = {a: (comp.state(c)[1], _summary(comp.logs(c))) for a, c in ids.items()}
        for a, c in sorted(ids.items()):  # what went wrong, if anything, shows in the output
            bad = [ln for ln in comp.logs(c).splitlines() if " WARNING " in ln or " ERROR " in ln]
            print(f"--- {a}: {len(bad)} warnings/errors", *bad[-12:], sep="\n")
        stop = comp.compose("stop", "ground", "world", timeout=120)
        assert stop.returncode == 0, stop.stderr
        ground = _summary(comp.logs("ground"))
        asked = _run(["docker", "exec", comp.container("scheduler"), "python", "-c", _TASKS])
        assert asked.returncode == 0, asked.stderr
        cluster = json.loads(asked.stdout)
        yield {"agents": agents, "ground": ground, "cut_s": cut_s, "cluster": cluster}
    finally:
        comp.down()


@docker
def test_every_measurement_lands_once_through_the_containers(composition: dict[str, Any]) -> None:
    # a step an agent skipped (behind the clock on a slow host) made no measurement
    skipped = {a: set(summary.get("skipped_steps") or []) for a, (_, summary) in
               composition["agents"].items()}  # fmt: skip
    # (few: at most one per UAV in all, and each UAV flew most of its steps)
    assert sum(len(v) for v in skipped.values()) <= UAVS, skipped
    assert all(len(v) <= STEPS // 4 for v in skipped.values()), skipped
    expected = sorted(f"{a}-m{s}" for a in AGENTS for s in range(STEPS) if s not in skipped[a])
    print(f"{len(expected)} measurements expected of {UAVS * STEPS}; skipped steps: {skipped}")
    for a, (code, summary) in composition["agents"].items():
        assert code == 0, f"{a} exited {code}"
        assert summary["steps_flown"] == STEPS and summary["queued"] == 0, summary
    ground = composition["ground"]
    assert ground["measurement_ids"] == expected
    assert ground["estimate_version"] >= 2
    # over mutual TLS with signed payloads (the keys service), nothing was refused
    assert ground["bad_messages"]["dropped"] == 0


@docker
def test_a_cut_ground_link_is_relayed_by_the_mesh(composition: dict[str, Any]) -> None:
    _, cut = composition["agents"][CUT]
    states = [s for _, s in cut["link_log"]]
    print(f"{CUT} ground link: {cut['link_log']}; cut {composition['cut_s']:.1f} s; "
          f"sent through a peer: {cut['relayed_sent']}")  # fmt: skip
    assert "relayed" in states, cut["link_log"]
    assert cut["relayed_sent"] > 0
    assert states[-1] == "direct"  # and back on its own link after the reconnect


def test_the_apt_mirror_comes_from_the_machines_sources(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "docker"))
    try:
        from apt_mirror import mirrors
    finally:
        sys.path.pop(0)
    (tmp_path / "sources.list.d").mkdir()
    (tmp_path / "sources.list.d" / "debian.sources").write_text(
        "Types: deb\nURIs: http://mirror.example/debian\nSuites: bookworm bookworm-updates\n"
        "Components: main\n\nTypes: deb\nURIs: http://mirror.example/debian-security\n"
        "Suites: bookworm-security\nComponents: main\n"
    )
    (tmp_path / "sources.list").write_text(
        "# comment\ndeb [arch=amd64] http://other.example/debian bookworm main\n"
    )
    assert mirrors("bookworm", tmp_path) == [
        "http://mirror.example/debian", "http://other.example/debian"
    ]  # fmt: skip
    assert mirrors("trixie", tmp_path) == []


@docker
def test_the_ground_ran_its_model_on_the_cluster_profile(composition: dict[str, Any]) -> None:
    """``--profile cluster --scale worker=2``: the ground's database members and its
    calibration's model runs were the Dask workers' tasks."""
    cluster = composition["cluster"]
    print(f"the scheduler's workers and tasks: {cluster}")
    assert cluster["workers"] == WORKERS
    tasks = cluster["tasks"]
    assert tasks.get("run_member", 0) >= 40 + 10  # the ground's 40 members and 10 hold-out
    assert tasks.get("fields_at", 0) > 0  # Dask strips the leading underscore of _fields_at
