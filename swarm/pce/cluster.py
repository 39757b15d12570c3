"""Where an ensemble's members run: local threads, local processes, or a Dask cluster.

:func:`ensemble_executor` opens one of three ``concurrent.futures`` executors for
:func:`~swarm.pce.ensemble.run_ensemble` and closes it after:

* ``scheduler="tcp://HOST:8786"``: the workers of a running Dask distributed
  cluster (``dask scheduler``, ``dask worker``; the ``[cluster]`` extra). Members
  are Dask tasks: a worker that dies mid-member has its tasks re-run on another by
  the scheduler (up to its ``allowed-failures``, 3 by default); a member that
  raises is not re-run (the model is deterministic: it would raise again);
* ``processes=N``: a spawn-based process pool of N local workers;
* neither: N local threads (the flood kernel releases the GIL), N the CPUs.

Every member is a pure function of its parameter vector and the results are
stacked in member order, so whichever executor ran them the database holds the
same numbers, to the bit on machines of the same CPU and software (its
``data_sha256`` shows it, :mod:`swarm.pce.h5hash`; tests/integration/test_cluster.py).
Only plain ``tcp://`` schedulers: a TLS one would need Dask's security settings,
which are not passed through.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import re
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any

from swarm.errors import InputError, SwarmError

__all__ = ["ClusterError", "check_scheduler_address", "ensemble_executor"]

_ADDRESS = re.compile(r"^tcp://[^\s/]+:\d+$")


class ClusterError(SwarmError):
    """The Dask scheduler cannot be reached, or has no workers."""


def check_scheduler_address(address: str) -> str:
    """``address`` if it is a Dask scheduler address (``tcp://HOST:PORT``), else InputError."""
    if not _ADDRESS.match(address):
        raise InputError(
            f"--scheduler {address!r}: expected a Dask scheduler address such as tcp://HOST:8786"
        )
    return address


def _client(address: str, timeout_s: float, workers_timeout_s: float) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'floodswarm[cluster]'"
        ) from None
    try:
        client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, and distributed's own on a bad peer
        raise ClusterError(
            f"no Dask scheduler answered at {address} within {timeout_s:g} s ({exc})"
        ) from None
    try:
        client.wait_for_workers(1, timeout=workers_timeout_s)
    except (OSError, TimeoutError):
        client.close()
        raise ClusterError(
            f"the Dask scheduler at {address} has no workers after {workers_timeout_s:g} s"
            " (start some: dask worker " + address + ")"
        ) from None
    return client


@contextlib.contextmanager
def ensemble_executor(
    scheduler: str | None = None,
    *,
    processes: int = 0,
    threads: int | None = None,
    timeout_s: float = 10.0,
    workers_timeout_s: float = 60.0,
) -> Iterator[Executor]:
    """The executor the members run on (module docstring); closed on exit.

    Raises
    ------
    InputError
        A bad address, both a scheduler and processes, negative counts, or no
        Dask installed.
    ClusterError
        No scheduler answers within ``timeout_s``, or it has no worker within
        ``workers_timeout_s``.
    """
    if processes < 0 or (threads is not None and threads < 1):
        raise InputError(f"processes must be >= 0 and threads >= 1, got {processes}, {threads}")
    if scheduler is not None:
        if processes:
            raise InputError("--scheduler and --processes exclude each other")
        client = _client(check_scheduler_address(scheduler), timeout_s, workers_timeout_s)
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
        return
    ex: Executor
    if processes:
        ex = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"))
    else:
        ex = ThreadPoolExecutor(max_workers=threads or os.cpu_count() or 1)
    try:
        yield ex
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
