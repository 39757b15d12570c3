"""From a flood scenario to a coefficient database: ensemble, fit, hold-out.

The ground station's numerics in one call (:func:`build_database`):

1. sample ``members`` parameter vectors from the scenario's priors (Latin
   hypercube, seeded) plus ``holdout`` more for validation (another seed);
2. run the flood model for each (parallel threads: the numba kernel
   releases the GIL; or any :class:`concurrent.futures.Executor`), keeping
   their outputs in memory or, for a grid too large for that, in a scratch
   file (:mod:`swarm.pce.members`);
3. fit a Hermite PCE of the chosen order to vx, vy and depth at every cell
   and output step, a block of cells at a time (:mod:`swarm.pce.blockfit`);
4. evaluate it on the hold-out members: relative error overall and per step,
   and split into the cells wet in every member at that step ("always wet")
   and the cells wet in some members only (the wet/dry edge, where a smooth
   expansion of a field that switches on and off does worst); and per cell
   and step, the root-mean-square error, stored with the database as the
   surrogate's own error where a drifter lands;
5. write the database (:mod:`swarm.pce.database`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from concurrent.futures import Executor, ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from swarm.errors import InputError
from swarm.flood.model import run_flood
from swarm.flood.scenario import Scenario
from swarm.pce.blockfit import fit_blocks, score_reduction_blocks
from swarm.pce.database import (
    CoefficientDatabase,
    GridInfo,
    database_data_sha256,
    write_database,
)
from swarm.pce.ensemble import stream_ensemble
from swarm.pce.expansion import n_terms
from swarm.pce.members import DEFAULT_LIMIT_BYTES, MemberStore
from swarm.pce.reduced import grow_water
from swarm.pce.sampling import Prior, sample_priors

__all__ = ["BuildReport", "build_database", "run_member", "scenario_grid"]

VARS = ("vx", "vy", "depth")


def run_member(scenario: Scenario, params: npt.NDArray[np.float64]) -> dict[str, np.ndarray]:
    """One ensemble member: the flood model at ``params`` (prior order)."""
    values = dict(zip(scenario.parameter_names, (float(v) for v in params), strict=True))
    r = run_flood(scenario.setup(values))
    return {"vx": r.vx, "vy": r.vy, "depth": r.depth}


@dataclass(frozen=True)
class BuildReport:
    """What :func:`build_database` did, for the command's output."""

    path: str
    members: int
    holdout: int
    order: int
    grid: tuple[int, int]
    steps: int
    ensemble_s: float
    fit_s: float
    total_s: float
    holdout_rel_error: dict[str, float]
    holdout_always_wet: dict[str, float]
    holdout_wet_dry_edge: dict[str, float]
    holdout_per_step: dict[str, list[float]]
    content_sha256: str
    #: the hash of the numbers (no creation time): equal for every executor that ran them
    data_sha256: str
    #: the reduced database, if one was asked for: path, bytes (and the dense file's), the
    #: share of cells and steps kept, hold-out errors on drifter water dense and reduced
    reduced: dict[str, Any] | None = None
    #: whether the members' outputs went to a scratch file (over ``memory_limit_bytes``)
    members_on_disk: bool = False

    def as_json(self) -> dict[str, Any]:
        """Plain-JSON form (NaN as None)."""

        def clean(v: Any) -> Any:
            if isinstance(v, float):
                return None if not np.isfinite(v) else round(v, 6)
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list | tuple):
                return [clean(x) for x in v]
            return v

        return {k: clean(v) for k, v in self.__dict__.items()}


def _priors(scenario: Scenario) -> list[Prior]:
    if not scenario.priors:
        raise InputError(f"scenario {scenario.name!r} has no [priors]: nothing to expand over")
    return [Prior(p.name, p.mean, p.std, p.unit) for p in scenario.priors]


def build_database(
    scenario: Scenario,
    out: str | Path,
    *,
    members: int = 20,
    holdout: int = 10,
    order: int = 1,
    seed: int = 0,
    executor: Executor | None = None,
    progress: bool = True,
    reduced: str | Path | None = None,
    draft_m: float = 0.05,
    quanta: Mapping[str, float] | None = None,
    margin_cells: int = 1,
    memory_limit_bytes: int = DEFAULT_LIMIT_BYTES,
    scratch_dir: str | Path | None = None,
    keep_members: str | Path | None = None,
) -> BuildReport:
    """Run the ensemble, fit the PCE, validate it and write the database.

    With ``reduced``, also write its reduced form there (:mod:`swarm.pce.reduced`:
    the drifter water of the training members at ``draft_m`` grown by
    ``margin_cells``, ``quanta`` per variable) and score both on the hold-out members' drifter water.

    The members' outputs stay in memory up to ``memory_limit_bytes`` (each of the
    training and the hold-out ensemble), else go to a scratch file in ``scratch_dir``
    (default: the system's temporary folder) as float32, removed at the end
    (:mod:`swarm.pce.members`); the fit reads them a block of cells at a time
    (:mod:`swarm.pce.blockfit`). With ``keep_members`` (a folder) they go to
    ``train.h5`` and ``holdout.h5`` there and stay, with their ``xi`` and ``params``
    (:meth:`swarm.pce.members.MemberStore.open`).

    Raises
    ------
    InputError
        No priors, too few members for the order, bad counts.
    """
    if members < 1 or holdout < 0:
        raise InputError(f"members must be >= 1 and holdout >= 0, got {members}, {holdout}")
    if order < 1:
        raise InputError(f"order must be >= 1, got {order}")
    priors = _priors(scenario)
    need = n_terms(len(priors), order)
    if members < need:
        raise InputError(
            f"{members} members cannot fit an order-{order} PCE in {len(priors)} parameters "
            f"({need} terms); use --members {need} or more"
        )
    t0 = time.perf_counter()
    params, xi = sample_priors(priors, members, seed=seed)
    fn = partial(run_member, scenario)
    own = executor is None
    ex = executor or ThreadPoolExecutor(max_workers=min(os.cpu_count() or 1, max(members, 1)))
    with ExitStack() as stack:
        store = partial(MemberStore, limit_bytes=memory_limit_bytes, scratch_dir=scratch_dir)
        kept = None if keep_members is None else Path(keep_members)
        if kept is not None:  # a new pair: no hold-out file of another build beside it
            kept.mkdir(parents=True, exist_ok=True)
            for name in ("train.h5", "holdout.h5"):
                (kept / name).unlink(missing_ok=True)
        train = stack.enter_context(store(members, keep=kept and kept / "train.h5"))
        train.set_meta(xi=xi, params=params)
        test = None
        if holdout > 0:
            test = stack.enter_context(store(holdout, keep=kept and kept / "holdout.h5"))
        xi_t = np.zeros((0, len(priors)))
        try:
            stream_ensemble(fn, params, train.put, executor=ex, progress=progress)
            if test is not None:
                p_t, xi_t = sample_priors(priors, holdout, seed=seed + 1_000_003, method="random")
                test.set_meta(xi=xi_t, params=p_t)
                stream_ensemble(fn, p_t, test.put, executor=ex, progress=progress, desc="hold-out")
        finally:
            if own:
                ex.shutdown()
        t1 = time.perf_counter()
        fit = fit_blocks(
            train, xi, order, priors, test=test, xi_test=xi_t if test is not None else None,
            flood_threshold_m=scenario.flood_threshold_m, draft_m=draft_m, progress=progress,
        )  # fmt: skip
        t2 = time.perf_counter()
        times = np.arange(1, train.shapes["vx"][0] + 1, dtype=np.float64) * scenario.output_dt_s
        db = CoefficientDatabase(
            grid=scenario_grid(scenario), times_s=times, priors=tuple(priors), order=order,
            indices=fit.indices, coef=fit.coef, members=members, holdout=fit.holdout,
            error_maps=fit.error_maps,
        )  # fmt: skip
        digest = write_database(out, db)
        data_digest = database_data_sha256(out)
        red_report = None
        if reduced is not None:
            red_report = _reduce(
                db, Path(out), Path(reduced), grow_water(fit.water, margin_cells), xi_t, test,
                draft_m, quanta, data_digest,
            )  # fmt: skip
            red_report["margin_cells"] = margin_cells
        on_disk = train.on_disk
    t3 = time.perf_counter()
    return BuildReport(
        path=str(out),
        members=members,
        holdout=holdout,
        order=order,
        grid=scenario.terrain.shape,
        steps=int(times.size),
        ensemble_s=t1 - t0,
        fit_s=t2 - t1,
        total_s=t3 - t0,
        holdout_rel_error=fit.overall,
        holdout_always_wet=fit.always_wet,
        holdout_wet_dry_edge=fit.wet_dry_edge,
        holdout_per_step=fit.per_step,
        content_sha256=digest,
        data_sha256=data_digest,
        reduced=red_report,
        members_on_disk=on_disk,
    )


def _reduce(
    db: CoefficientDatabase, out: Path, path: Path, water: np.ndarray,
    xi_t: np.ndarray, test: MemberStore | None, draft_m: float,
    quanta: Mapping[str, float] | None, data_digest: str,
) -> dict[str, Any]:  # fmt: skip
    """Write ``db``'s reduced form to ``path``; its report (:attr:`BuildReport.reduced`).
    ``data_digest``: the dense file's ``data_sha256``, which the reduced one records."""
    from swarm.pce.reduced import DEFAULT_QUANTA, ReducedDatabase, write_reduced

    if path.resolve() == out.resolve():
        raise InputError(f"reduced: {path} is the database's own file")
    red = ReducedDatabase.from_dense(
        db, water, draft_m=draft_m, quanta=quanta or DEFAULT_QUANTA,
        source_data_sha256=data_digest,
    )  # fmt: skip
    write_reduced(path, red)
    rep: dict[str, Any] = {
        "path": str(path), "bytes": path.stat().st_size, "dense_bytes": out.stat().st_size,
        "kept_fraction": red.kept_fraction, "draft_m": draft_m, "quanta": dict(red.quanta),
    }  # fmt: skip
    if test is not None:
        coef = {v: np.asarray(c, dtype=np.float32) for v, c in db.coef.items()}
        score = score_reduction_blocks(coef, db.indices, water, red.quanta, test, xi_t, draft_m)
        rep["holdout_water_error"] = {"dense": score.dense, "reduced": score.reduced}
        rep["worst_increase"] = score.worst_increase()
    return rep


def scenario_grid(scenario: Scenario) -> GridInfo:
    """The grid (size, cell sizes, CRS, corner) of a scenario's terrain."""
    ter = scenario.terrain
    a, _, c, _, e, f = ter.transform
    return GridInfo(
        ny=ter.shape[0], nx=ter.shape[1], dx_m=float(a), dy_m=float(e), crs=ter.crs,
        origin=(float(c), float(f)),
    )  # fmt: skip
