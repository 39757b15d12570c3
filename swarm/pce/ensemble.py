"""Run a model over an ensemble of parameter vectors, in parallel.

:func:`run_ensemble` calls ``model_fn(params[i])`` for every member on a
:class:`concurrent.futures.Executor` and stacks the outputs member by member.
Any executor works:

* the default, a :class:`~concurrent.futures.ProcessPoolExecutor` with
  ``min(os.cpu_count(), n)`` workers started by ``spawn`` (safe when the model
  uses numba or OpenMP threads, which ``fork`` is not);
* a :class:`~concurrent.futures.ThreadPoolExecutor`, for models that release
  the GIL (numba ``nogil``) or for tests;
* a Dask cluster: ``distributed.Client(...).get_executor()`` returns a
  ``concurrent.futures.Executor`` that runs members on the cluster's workers.

With a process pool or Dask, ``model_fn`` is pickled: it must be a module-level
function (not a lambda or a nested function), or a :func:`functools.partial`
of one, e.g. ``partial(run_flood, dem=dem, hours=6)``. With ``spawn`` the
calling script needs the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Mapping
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from swarm.errors import InputError
from swarm.pce.errors import PCEError

__all__ = ["ModelFn", "run_ensemble"]

#: A model: one parameter vector (k,) in physical units -> named output arrays.
ModelFn = Callable[[npt.NDArray[np.float64]], Mapping[str, npt.ArrayLike]]


def _describe(params: npt.NDArray[np.float64]) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in params) + "]"


def run_ensemble(
    model_fn: ModelFn,
    params: npt.ArrayLike,
    *,
    executor: Executor | None = None,
    progress: bool = True,
) -> dict[str, npt.NDArray[Any]]:
    """Run ``model_fn`` for every row of ``params`` and stack the outputs.

    Parameters
    ----------
    model_fn : callable
        ``model_fn(params_row) -> dict[str, ndarray]``; ``params_row`` is a
        float64 array of shape (k,) in physical units. Every member must return
        the same keys, shapes and dtypes, e.g. ``{"vx": (T, ny, nx), ...}``.
        Picklable for process pools and Dask (module docstring).
    params : array_like, shape (n, k)
        One parameter vector per member, e.g. the ``params`` of
        :func:`~swarm.pce.sampling.sample_priors`.
    executor : concurrent.futures.Executor, optional
        Where to run the members. Default: a spawn-based process pool of
        ``min(os.cpu_count(), n)`` workers, shut down on return. A given
        executor is left running.
    progress : bool
        Show a tqdm progress bar (members done).

    Returns
    -------
    dict of str to ndarray
        For each output name, the members' outputs stacked in member order:
        shape (n, ...) with the member's shape and dtype.

    Raises
    ------
    swarm.errors.InputError
        ``params`` not of shape (n, k) with n >= 1.
    PCEError
        A member raised (the message names its index and parameters; the
        original exception is the cause) or returned outputs whose names,
        shapes or dtypes differ from the others'. Members not yet started are
        cancelled; running ones finish in the background (Python cannot stop
        them) and the default pool waits for them before raising.
    """
    p = np.asarray(params, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 1:
        raise InputError(f"params: expected shape (n, k) with n >= 1, got {p.shape}")
    n = p.shape[0]
    own = executor is None
    if executor is None:
        executor = ProcessPoolExecutor(
            max_workers=min(os.cpu_count() or 1, n),
            mp_context=multiprocessing.get_context("spawn"),
        )
    futures: list[Future[Mapping[str, npt.ArrayLike]]] = []
    try:
        futures = [executor.submit(model_fn, p[i].copy()) for i in range(n)]
        member = {f: i for i, f in enumerate(futures)}
        out: dict[str, npt.NDArray[Any]] | None = None
        first = -1
        with tqdm(total=n, desc="ensemble", unit="member", disable=not progress) as bar:
            for fut in as_completed(futures):
                i = member[fut]
                try:
                    result = fut.result()
                except Exception as exc:
                    raise PCEError(
                        f"ensemble member {i} (params {_describe(p[i])}) failed: "
                        f"{type(exc).__name__}: {exc}"
                    ) from exc
                if not isinstance(result, Mapping) or not result:
                    raise PCEError(
                        f"ensemble member {i} (params {_describe(p[i])}) returned "
                        f"{type(result).__name__}, expected a non-empty dict of arrays"
                    )
                arrays = {str(key): np.asarray(v) for key, v in result.items()}
                if out is None:
                    out = {key: np.empty((n, *a.shape), dtype=a.dtype) for key, a in arrays.items()}
                    first = i
                elif arrays.keys() != out.keys():
                    raise PCEError(
                        f"ensemble member {i} returned outputs {sorted(arrays)}, "
                        f"member {first} returned {sorted(out)}"
                    )
                for key, a in arrays.items():
                    ref = out[key]
                    if a.shape != ref.shape[1:] or a.dtype != ref.dtype:
                        raise PCEError(
                            f"ensemble member {i} returned {key!r} of shape {a.shape} and dtype "
                            f"{a.dtype}, member {first} {ref.shape[1:]} and {ref.dtype}"
                        )
                    ref[i] = a
                bar.update(1)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    if out is None:  # unreachable: n >= 1 and every member returned
        raise PCEError("ensemble produced no outputs")
    return out
