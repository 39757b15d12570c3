"""Ensemble members per second on a real Dask cluster: 1 worker against 2, and local threads.

A ``dask scheduler`` and single-threaded ``dask worker`` processes on loopback run
the members of a scenario (default: the whole Big Tujunga catchment, 1197 x 643
cells). Each worker first runs one member of the canyon (numba's compile, which
every worker pays once) so the timed members are all warm. For each worker count
the same ``--members`` parameter vectors run through
:func:`swarm.pce.ensemble.run_ensemble` on the cluster's executor; the anchor is
the same members on local threads (:func:`swarm.pce.cluster.ensemble_executor`
without a scheduler), the default without a cluster. It prints members/s, the
ratio of 2 workers to 1 (the #19 target: >= 1.8x) and whether every run's
outputs are the same to the bit (a SHA-256 of the stacked arrays).

On 2 cores, 2 workers is the most this machine can show; a bigger cluster's
figure is projected from the per-member cost and this scaling (docs/scale.md).

    python benchmarks/bench_cluster.py                          # catchment, 4 members
    python benchmarks/bench_cluster.py --scenario bigtujunga --members 8 --json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _warm(_: Any = None) -> float:
    """One canyon member (the numba kernels compiled in this worker); its seconds."""
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import run_member

    sc = load_scenario("canyon")
    t0 = time.perf_counter()
    run_member(sc, np.array([p.mean for p in sc.priors]))
    return time.perf_counter() - t0


def _digest(out: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(out):
        h.update(k.encode())
        h.update(np.ascontiguousarray(out[k]).view(np.uint8))
    return h.hexdigest()


class Cluster:
    """``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes."""

    def __init__(self, folder: Path, workers: int) -> None:
        sf = folder / f"scheduler-{workers}.json"
        self.procs = [subprocess.Popen(
            ["dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sf)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )]  # fmt: skip
        end = time.monotonic() + 60
        while not sf.exists() and time.monotonic() < end:
            time.sleep(0.1)
        try:
            self.address = json.loads(sf.read_text())["address"]
        except BaseException:
            self.close()
            raise
        for i in range(workers):
            self.procs.append(subprocess.Popen(
                ["dask", "worker", self.address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard", "--name", f"w{i}"],
                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ))  # fmt: skip

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _on_cluster(fn: Any, params: np.ndarray, workers: int, folder: Path) -> dict[str, Any]:
    from distributed import Client

    from swarm.pce.cluster import ensemble_executor
    from swarm.pce.ensemble import run_ensemble

    cl = Cluster(folder, workers)
    try:
        with Client(cl.address, timeout="30s") as c:
            c.wait_for_workers(workers, timeout=120)
            warm = c.run(_warm)  # every worker, once
        with ensemble_executor(cl.address) as ex:
            t0 = time.perf_counter()
            out = run_ensemble(fn, params, executor=ex, progress=True)
            dt = time.perf_counter() - t0
    finally:
        cl.close()
    return {"workers": workers, "seconds": dt, "members_per_s": len(params) / dt,
            "warm_s": sorted(warm.values()), "sha256": _digest(out)}  # fmt: skip


def _on_threads(fn: Any, params: np.ndarray, threads: int) -> dict[str, Any]:
    from swarm.pce.cluster import ensemble_executor
    from swarm.pce.ensemble import run_ensemble

    _warm()
    with ensemble_executor(threads=threads) as ex:
        t0 = time.perf_counter()
        out = run_ensemble(fn, params, executor=ex, progress=True)
        dt = time.perf_counter() - t0
    return {"threads": threads, "seconds": dt, "members_per_s": len(params) / dt,
            "sha256": _digest(out)}  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="bigtujunga-catchment")
    p.add_argument("--members", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-threads", action="store_true", help="skip the local-threads anchor")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    if a.members < 2:
        p.error("--members must be at least 2 (two workers)")
    from swarm.flood.scenario import load_scenario
    from swarm.pce.build import run_member
    from swarm.pce.sampling import Prior, sample_priors

    sc = load_scenario(a.scenario)
    priors = [Prior(q.name, q.mean, q.std, q.unit) for q in sc.priors]
    params, _ = sample_priors(priors, a.members, seed=a.seed)
    fn = partial(run_member, sc)
    runs: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        runs["dask1"] = _on_cluster(fn, params, 1, Path(tmp))
        runs["dask2"] = _on_cluster(fn, params, 2, Path(tmp))
    if not a.no_threads:
        runs["threads2"] = _on_threads(fn, params, 2)
    ratio = runs["dask2"]["members_per_s"] / runs["dask1"]["members_per_s"]
    same = len({r["sha256"] for r in runs.values()}) == 1
    summary = {"scenario": a.scenario, "grid": list(sc.terrain.shape), "members": a.members,
               "runs": runs, "ratio_2_to_1": ratio, "identical": same,
               "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    if a.json:
        print(json.dumps(summary))
    else:
        print(f"{a.scenario} {sc.terrain.shape[0]}x{sc.terrain.shape[1]}, {a.members} members")
        for name, r in runs.items():
            print(f"  {name:<9} {r['seconds']:8.1f} s  {r['members_per_s']:.4f} members/s"
                  f"  ({r['seconds'] / a.members:.1f} s a member)")  # fmt: skip
        print(f"  2 workers / 1: {ratio:.2f}x (target >= 1.8x); outputs identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
