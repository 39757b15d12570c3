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

__all__ = ["ModelFn", "run_ensemble", "stream_ensemble"]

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
        As :func:`stream_ensemble`.
    """
    n = _checked_params(params).shape[0]
    out: dict[str, npt.NDArray[Any]] = {}

    def stack(i: int, arrays: Mapping[str, npt.NDArray[Any]]) -> None:
        if not out:
            out.update({k: np.empty((n, *a.shape), dtype=a.dtype) for k, a in arrays.items()})
        for k, a in arrays.items():
            out[k][i] = a

    stream_ensemble(model_fn, params, stack, executor=executor, progress=progress)
    return out


def _checked_params(params: npt.ArrayLike) -> npt.NDArray[np.float64]:
    p = np.asarray(params, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 1:
        raise InputError(f"params: expected shape (n, k) with n >= 1, got {p.shape}")
    return p


def stream_ensemble(
    model_fn: ModelFn,
    params: npt.ArrayLike,
    sink: Callable[[int, Mapping[str, npt.NDArray[Any]]], None],
    *,
    executor: Executor | None = None,
    progress: bool = True,
    desc: str = "ensemble",
) -> None:
    """Run ``model_fn`` for every row of ``params``, handing each member's outputs to ``sink``.

    ``sink(i, arrays)`` is called in this thread, once per member, as members
    finish (in any order; ``i`` says which), so an ensemble larger than memory
    can go to disk member by member (:class:`swarm.pce.members.MemberStore`).
    Every member's outputs are checked against the first's names, shapes and
    dtypes before the sink sees them. ``model_fn``, ``params``, ``executor``
    and ``progress`` as in :func:`run_ensemble`.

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
    p = _checked_params(params)
    n = p.shape[0]
    own = executor is None
    if executor is None:
        executor = ProcessPoolExecutor(
            max_workers=min(os.cpu_count() or 1, n),
            mp_context=multiprocessing.get_context("spawn"),
        )
    # the pending futures only: a finished member's arrays are freed once the sink has them
    # (as_completed drops its own references as it yields)
    member: dict[Future[Mapping[str, npt.ArrayLike]], int] = {}
    try:
        for i in range(n):
            member[executor.submit(model_fn, p[i].copy())] = i
        ref: dict[str, tuple[tuple[int, ...], np.dtype[Any]]] | None = None
        first = -1
        with tqdm(total=n, desc=desc, unit="member", disable=not progress) as bar:
            for fut in as_completed(list(member)):
                i = member.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:
                    raise PCEError(
                        f"ensemble member {i} (params {_describe(p[i])}) failed: "
                        f"{type(exc).__name__}: {exc}"
                    ) from exc
                del fut
                if not isinstance(result, Mapping) or not result:
                    raise PCEError(
                        f"ensemble member {i} (params {_describe(p[i])}) returned "
                        f"{type(result).__name__}, expected a non-empty dict of arrays"
                    )
                arrays = {str(key): np.asarray(v) for key, v in result.items()}
                del result
                if ref is None:
                    ref = {key: (a.shape, a.dtype) for key, a in arrays.items()}
                    first = i
                _check_like(i, arrays, ref, first)
                sink(i, arrays)
                del arrays
                bar.update(1)
    except BaseException:
        for pending in member:
            pending.cancel()
        raise
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)


def _check_like(
    i: int,
    arrays: Mapping[str, npt.NDArray[Any]],
    ref: Mapping[str, tuple[tuple[int, ...], np.dtype[Any]]],
    first: int,
) -> None:
    if arrays.keys() != ref.keys():
        raise PCEError(
            f"ensemble member {i} returned outputs {sorted(arrays)}, member {first} returned {sorted(ref)}"
        )
    for key, a in arrays.items():
        shape, dtype = ref[key]
        if a.shape != shape or a.dtype != dtype:
            raise PCEError(
                f"ensemble member {i} returned {key!r} of shape {a.shape} and dtype "
                f"{a.dtype}, member {first} {shape} and {dtype}"
            )
