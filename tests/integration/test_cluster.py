"""Ensembles on a real Dask cluster: a ``dask scheduler`` and ``dask worker`` processes.

The database is the same to the bit whichever executor ran the members (its
``data_sha256``), a worker killed mid-ensemble costs nothing but time, and a bad or
silent scheduler address is one line.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[2]


def slow_square(delay_s: float, params: np.ndarray) -> dict[str, np.ndarray]:
    """A member that takes ``delay_s`` (long enough to kill its worker under it)."""
    time.sleep(delay_s)
    return {"y": np.asarray(params, dtype=np.float64) ** 2}


class Cluster:
    """A scheduler and ``n`` single-threaded worker processes, on loopback."""

    def __init__(self, folder: Path, workers: int) -> None:
        self.folder = folder
        self.file = folder / "scheduler.json"
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        self.env = env
        self.workers: list[subprocess.Popen[bytes]] = []
        self.scheduler = subprocess.Popen(
            ["dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(self.file)],
            env=env, stdout=subprocess.DEVNULL, stderr=(folder / "scheduler.log").open("wb"),
        )  # fmt: skip
        end = time.monotonic() + 60
        while not self.file.exists() and time.monotonic() < end:
            time.sleep(0.1)
        try:
            self.address = json.loads(self.file.read_text())["address"]
            self.workers = [self.add_worker(i) for i in range(workers)]
            self.wait_for(workers)
        except BaseException:
            self.close()
            raise

    def add_worker(self, i: int) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            ["dask", "worker", self.address, "--nthreads", "1", "--nworkers", "1",
             "--no-dashboard", "--name", f"w{i}"],
            env=self.env, cwd=REPO, stdout=subprocess.DEVNULL,
            stderr=(self.folder / f"worker{i}.log").open("wb"),
        )  # fmt: skip

    def wait_for(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n, timeout=120)

    def close(self) -> None:
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.terminate()
        for p in [*self.workers, self.scheduler]:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    c = Cluster(tmp_path_factory.mktemp("cluster"), workers=2)
    try:
        yield c
    finally:
        c.close()


def _ensemble(out: Path, *extra: str) -> dict:
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "ground", "ensemble", "--members", "8",
         "--holdout", "3", "--order", "1", "--out", str(out), "--json", *extra],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout)


@pytest.mark.slow
def test_the_same_database_from_threads_processes_and_dask(
    cluster: Cluster, tmp_path: Path
) -> None:
    dask = _ensemble(tmp_path / "dask.h5", "--scheduler", cluster.address)
    threads = _ensemble(tmp_path / "threads.h5")
    procs = _ensemble(tmp_path / "procs.h5", "--processes", "2")
    assert dask["executor"] == f"dask {cluster.address}" and threads["executor"] == "threads"
    assert dask["data_sha256"] == threads["data_sha256"] == procs["data_sha256"]
    assert len(dask["data_sha256"]) == 64
    # the content hash differs only by the creation time it covers
    assert dask["content_sha256"] != threads["content_sha256"]


@pytest.mark.slow
def test_a_worker_killed_mid_ensemble_is_retried(cluster: Cluster) -> None:
    from swarm.pce.cluster import ensemble_executor
    from swarm.pce.ensemble import run_ensemble

    params = np.arange(24, dtype=np.float64).reshape(12, 2)
    done: dict[str, dict[str, np.ndarray]] = {}
    with ensemble_executor(cluster.address) as ex:
        fn = partial(slow_square, 1.0)
        t = threading.Thread(
            target=lambda: done.update(out=run_ensemble(fn, params, executor=ex, progress=False))
        )
        t.start()
        time.sleep(2.5)  # each worker is inside its third member
        assert t.is_alive()
        cluster.workers[0].send_signal(signal.SIGKILL)
        cluster.workers[0].wait(timeout=30)
        t.join(timeout=120)
    assert not t.is_alive()
    np.testing.assert_array_equal(done["out"]["y"], params**2)
    cluster.workers[0] = cluster.add_worker(2)  # two workers again for the next test
    cluster.wait_for(2)


def test_bad_scheduler_addresses_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarm.cli import main

    base = ["ground", "ensemble", "--members", "6", "--out", str(tmp_path / "x.h5")]
    for extra, code, text in [
        (["--scheduler", "localhost:8786"], 2,
         "expected a Dask scheduler address such as tcp://HOST:8786"),
        (["--scheduler", "tls://10.0.0.1:8786"], 2, "expected a Dask scheduler address"),
        (["--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "2"], 1,
         "no Dask scheduler answered at tcp://127.0.0.1:9 within 2 s"),
        (["--scheduler", "tcp://127.0.0.1:9", "--processes", "2"], 2, "exclude each other"),
        (["--reduced", str(tmp_path / "x.h5")], 2, "the same file as --out"),
    ]:  # fmt: skip
        assert main([*base, *extra]) == code, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], (extra, err)
    assert not (tmp_path / "x.h5").exists()


def _task_counts(address: str) -> dict[str, int]:
    """Tasks the scheduler has finished so far (reached memory; ``state_counts`` counts
    every state a task passed through), by the name of their function (its prefix)."""
    from distributed import Client

    def counts(dask_scheduler: Any) -> dict[str, int]:
        return {
            k: int(p.state_counts.get("memory", 0)) for k, p in dask_scheduler.task_prefixes.items()
        }

    with Client(address, timeout="30s") as c:
        return dict(c.run_on_scheduler(counts))


def _ran_since(before: dict[str, int], address: str) -> set[str]:
    after = _task_counts(address)
    return {k for k, n in after.items() if n > before.get(k, 0)}


@pytest.mark.slow
def test_a_refit_on_the_cluster_is_the_local_one(cluster: Cluster) -> None:
    from swarm.flood.scenario import load_scenario
    from swarm.pce.cluster import ensemble_executor
    from swarm.sensing.posterior import fields_function

    scenario = load_scenario("canyon")
    points = np.array([[0.0, 0.0, 0.0, 0.0], [0.5, -0.5, 0.2, 1.0], [-1.0, 0.3, 0.0, -0.2]])
    local = fields_function(scenario, workers=2)(points)
    before = _task_counts(cluster.address)
    with ensemble_executor(cluster.address) as ex:
        remote = fields_function(scenario, executor=ex)(points)
    assert remote.shape == local.shape and remote.dtype == local.dtype
    assert np.array_equal(remote, local)
    assert "fields_at" in _ran_since(before, cluster.address)  # Dask strips the underscore


@pytest.mark.slow
def test_the_ground_builds_and_calibrates_on_the_cluster(cluster: Cluster, tmp_path: Path) -> None:
    before = _task_counts(cluster.address)
    res = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "ground", "--mission", "m1", "--listen",
         "tcp/127.0.0.1:0", "--data-dir", str(tmp_path / "g"), "--members", "8", "--order", "1",
         "--calibration-seeds", "2", "--dashboard", "off", "--duration", "2", "--json",
         "--scheduler", cluster.address],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.strip().splitlines()[-1])["estimate_version"] >= 1
    # the ensemble's members and the calibration's model runs were the cluster's tasks
    assert {"run_member", "fields_at"} <= _ran_since(before, cluster.address)
