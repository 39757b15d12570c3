"""The ground's posterior estimator: the flood model re-fitted around each new posterior.

:class:`PosteriorEstimator` holds the ground's current
:class:`~swarm.sensing.posterior.Posterior` and updates it from every
measurement so far (:func:`~swarm.sensing.posterior.update_posterior`: local
re-fits of the flood model, a full model-error covariance). Its
:class:`~swarm.sensing.posterior.ModelError` is measured when the estimator
starts (:func:`~swarm.world.calibrate.calibrate_model_error`, on worlds of
seeds no mission uses: about 3 s on the canyon), or given.

What it publishes (:meth:`PosteriorEstimator.fields`) is the flood at the
posterior mean from the latest measured step on, read off the local
surrogate, and the surrogate itself for the next ``local_steps`` steps: its
Jacobian and its error (fit residual and model error), the database the
agents plan on.
"""

from __future__ import annotations

import logging
from concurrent.futures import Executor
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.pce.database import CoefficientDatabase
from swarm.sensing.posterior import (
    ModelError,
    Posterior,
    Reads,
    fields_function,
    prior_posterior,
    update_posterior,
)

__all__ = ["CALIBRATION_SEED0", "PosteriorEstimator"]

log = logging.getLogger(__name__)

#: First seed of the model-error calibration worlds (missions use small seeds).
CALIBRATION_SEED0 = 100_000


class PosteriorEstimator:
    """The posterior of the flood parameters, on the scenario's flood model (module docstring).

    Parameters
    ----------
    scenario : Scenario
        The ground's scenario (the database's).
    db : CoefficientDatabase
        Its PCE database (grid, steps and priors of what is published).
    model_error : ModelError, optional
        The flood model's error; None: calibrated now on ``calibration_seeds`` worlds.
    calibration_seeds : int
    draft_m : float
        Drifters' draft: the calibration counts only water at least this deep.
    local_steps : int
        Steps of the local surrogate published for the planners (>= 1).
    workers : int
        Threads of the model runs of a re-fit.
    executor : concurrent.futures.Executor, optional
        Where a re-fit's model runs go instead (e.g. a Dask cluster's); the same
        numbers either way.
    """

    def __init__(
        self,
        scenario: Any,
        db: CoefficientDatabase,
        *,
        model_error: ModelError | None = None,
        calibration_seeds: int = 6,
        draft_m: float = 0.05,
        local_steps: int = 6,
        workers: int = 2,
        executor: Executor | None = None,
    ) -> None:
        if local_steps < 1 or calibration_seeds < 1:
            raise InputError("local_steps and calibration_seeds must be >= 1")
        if scenario.parameter_names != tuple(p.name for p in db.priors):
            raise InputError("the scenario's parameters are not the database's")
        n = round(scenario.duration_s / scenario.output_dt_s)
        if n != db.times_s.size:
            raise InputError(
                f"the scenario has {n} output steps, the database {db.times_s.size}: "
                "build the database from this scenario"
            )
        self.db = db
        self.local_steps = int(local_steps)
        self.fields_fn = fields_function(scenario, workers=workers, executor=executor)
        self.calibration: dict[str, Any] = {}
        if model_error is None:
            from swarm.world.calibrate import calibrate_model_error

            first = min(round(scenario.sensing_start_s / scenario.output_dt_s), n - 1)
            seeds = range(CALIBRATION_SEED0, CALIBRATION_SEED0 + calibration_seeds)
            model_error, self.calibration = calibrate_model_error(
                scenario, self.fields_fn, first=first, steps=n - first, seeds=seeds,
                draft_m=draft_m,
            )  # fmt: skip
            log.info("ground: model error calibrated on %d worlds: %s", len(seeds), model_error)
        self.model_error = model_error
        self.posterior: Posterior = prior_posterior(self.fields_fn, len(db.priors))

    def update(self, reads: Reads) -> Posterior:
        """The posterior given every read so far (from the previous posterior)."""
        self.posterior = update_posterior(reads, self.fields_fn, self.model_error, self.posterior)
        return self.posterior

    def fields(self, first: int) -> dict[str, Any]:
        """The published flood from ``first`` on, and the local surrogate (module docstring)."""
        p = self.posterior
        f = p.fit
        flood = f.values[first:] + np.einsum("tyxqk,k->tyxq", f.jac[first:], p.mean - f.centre)
        local = f.surrogate(p.mean, self.model_error, first=first, steps=self.local_steps)
        lo, hi = p.ci90
        return {
            "xi": p.mean,
            "cov": 0.5 * (p.cov + p.cov.T),
            "depth": np.maximum(flood[..., 2], 0.0).astype(np.float32),
            "velocity": flood[..., :2].astype(np.float32),
            "credible_lower": lo,
            "credible_upper": hi,
            "local_jacobian": local.jac.astype(np.float32),
            "local_error": local.error.astype(np.float32),
            "bounds": p.membership,
        }

    @property
    def information(self) -> NDArray[np.float64]:
        """The posterior's information matrix."""
        return np.asarray(np.linalg.inv(self.posterior.cov), dtype=np.float64)
