"""The agent's planning step: one call of :func:`swarm.sensing.step.plan_step`, and its certificate.

The agent plans at once (:meth:`StepPlanner.solve`, the same plan on every
agent of the team from the same inputs). When the plan is not proven optimal
(more than two UAVs, a longer horizon, another criterion), the team's first
member by id certifies it on the worker, off the agent's loop
(:func:`swarm.sensing.step.certify_plan`: the lower bound of the convex
relaxation of :mod:`swarm.sensing.relax`, by cvxpy's SDP or Frank-Wolfe), and
posts the result back; :attr:`StepPlanner.certificates` holds one
:class:`~agents.report.PlanCertificate` per plan, the proven ones with gap 0.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.flight import Post, Worker, run_in_thread
from agents.report import PlanCertificate
from swarm.errors import SwarmError
from swarm.messages import FloodEstimate
from swarm.sensing.local import LocalSurrogate, WetPlan, plan_wet_step
from swarm.sensing.measurement import MeasurementModel
from swarm.sensing.model import FieldSurrogate
from swarm.sensing.reachable import reach_radius_m
from swarm.sensing.step import PlanSettings, StepPlan, certify_plan

__all__ = [
    "AUTO_CVXPY_MAX_SCALE",
    "CERTIFY_CHOICES",
    "StepPlanner",
    "local_surrogate",
    "planning_surrogate",
    "resolve_certify",
]

log = logging.getLogger(__name__)

#: ``certify`` settings: the SDP (cvxpy), Frank-Wolfe on the same relaxation, none, or auto
#: (cvxpy up to :data:`AUTO_CVXPY_MAX_SCALE` times real time, Frank-Wolfe faster: beside
#: three agents at x30 on 2 cores the SDP took 1.6-24 s a step, Frank-Wolfe 0.03-0.23 s)
CERTIFY_CHOICES = ("auto", "cvxpy", "fw", "off")
AUTO_CVXPY_MAX_SCALE = 5.0


def local_surrogate(est: FloodEstimate) -> LocalSurrogate | None:
    """The estimate's local surrogate (the ground's re-fit around the posterior), if it has one."""
    if est.local_jacobian is None or est.local_error is None:
        return None
    n = est.local_jacobian.shape[0]
    values = np.concatenate(
        [np.asarray(est.velocity[:n]), np.asarray(est.depth[:n])[..., None]], axis=-1
    )
    return LocalSurrogate(est.xi, est.first_step, values, est.local_jacobian, est.local_error)


def planning_surrogate(
    sur: FieldSurrogate, est: FloodEstimate | None, db_sha: str | None, t: int
) -> tuple[FieldSurrogate, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """(surrogate, (mean, covariance)) a plan at database step ``t`` is made on.

    The estimate's local surrogate where it holds step ``t``, else the
    database's ``sur``; the estimate's posterior when it is on this database,
    else the prior N(0, I).
    """
    if est is None or est.database_sha256 != db_sha:
        return sur, (np.zeros(sur.k), np.eye(sur.k))
    posterior = (np.asarray(est.xi, dtype=np.float64), np.asarray(est.cov, dtype=np.float64))
    local = local_surrogate(est)
    if local is not None and local.first <= t < local.shape[0]:
        return local, posterior
    return sur, posterior


def resolve_certify(certify: str, time_scale: float) -> str:
    """``certify`` with ``"auto"`` resolved for a mission flown at ``time_scale``."""
    if certify == "auto":
        return "cvxpy" if time_scale <= AUTO_CVXPY_MAX_SCALE else "fw"
    return certify


class StepPlanner:
    """Plans the team's drops and certifies them (module docstring).

    Parameters
    ----------
    agent_id : str
    horizon, criterion, radius_m, min_separation_m
        The agent's planning settings (:class:`~swarm.sensing.step.PlanSettings`).
    measurement : MeasurementModel
        The error model of a drop's reads (the planner's error bound; with
        ``depth_error_m``, depth rows too).
    draft_m : float
        The drifters' draft: no drop planned where the water is predicted
        shallower (:func:`swarm.sensing.local.dry_mask`).
    drift_s : float
        A drifter's drift before its read (the step's last ``tau_s``): no
        drop where it would float off the map by then.
    certify : str
        ``"cvxpy"``, ``"fw"`` or ``"off"`` (``"auto"`` resolved by :func:`resolve_certify`).
    worker, post : callable
        Runs a blocking job; hands its result to the agent's inbox.
    """

    def __init__(
        self, agent_id: str, *, horizon: int, criterion: str, radius_m: float,
        min_separation_m: float, measurement: MeasurementModel, certify: str,
        worker: Worker, post: Post, draft_m: float = 0.05, drift_s: float = 0.0,
    ) -> None:  # fmt: skip
        if certify not in CERTIFY_CHOICES or certify == "auto":
            raise SwarmError(
                f"certify must be one of {', '.join(CERTIFY_CHOICES)}, got {certify!r}"
            )
        self.id = agent_id
        self.horizon, self.criterion = int(horizon), str(criterion)
        self.radius_m, self.min_separation_m = float(radius_m), float(min_separation_m)
        self.measurement = measurement
        self.draft_m = float(draft_m)
        self.drift_s = float(drift_s)
        self.certify = certify
        self._post = post
        # certificates run on one thread of their own (joined on close: a solver thread
        # killed at interpreter exit aborts the process), or on the given worker (tests)
        self._pool = ThreadPoolExecutor(1, thread_name_prefix=f"{agent_id}-certify")
        self._worker: Worker = worker if worker is not run_in_thread else self._submit
        self._busy = False
        self.certificates: list[PlanCertificate] = []

    @classmethod
    def for_agent(cls, cfg: Any, *, worker: Worker, post: Post) -> StepPlanner:
        """From an :class:`~agents.agent_config.AgentConfig`."""
        return cls(
            cfg.agent_id, horizon=cfg.horizon, criterion=cfg.criterion,
            radius_m=reach_radius_m(cfg.speed_m_s, cfg.step_s, cfg.tau_s),
            min_separation_m=cfg.min_separation_m,
            measurement=MeasurementModel(
                delta_m_s=cfg.velocity_error_m_s, depth_error_m=cfg.depth_error_m
            ),
            certify=resolve_certify(cfg.certify, cfg.time_scale), worker=worker, post=post,
            draft_m=cfg.draft_m, drift_s=cfg.tau_s,
        )  # fmt: skip

    def _settings(self, *, certify: bool) -> PlanSettings:
        return PlanSettings(
            horizon=self.horizon, criterion=self.criterion, radius_m=self.radius_m,
            min_separation_m=self.min_separation_m, certify=certify,
            bound="fw" if self.certify == "fw" else "cvxpy",
        )  # fmt: skip

    def solve(
        self, sur: FieldSurrogate, posterior: tuple[NDArray[np.float64], NDArray[np.float64]],
        starts: NDArray[np.int64], team: list[str], *, step: int, db_step: int,
        spacing: tuple[float, float],
    ) -> WetPlan:  # fmt: skip
        """The team's plan of planning step ``step`` (database step ``db_step``), at once.

        ``posterior`` is (mean, covariance); the draft rule leaves out a UAV
        with no water in reach (:func:`swarm.sensing.local.plan_wet_step`).
        """
        settings = self._settings(certify=False)
        wet = plan_wet_step(sur, posterior, starts, settings, step=db_step, spacing=spacing,
                            measurement=self.measurement, draft_m=self.draft_m,
                            drift_s=self.drift_s)  # fmt: skip
        plan = wet.plan
        if plan is None:
            return wet
        members = [a for a, ok in zip(team, wet.able, strict=True) if ok]
        if plan.proven_optimal or plan.gap is not None:
            self.certificates.append(_certificate(step, members, plan))
        elif self.certify != "off" and plan.criterion == "a_opt" and members[0] == self.id:
            info = np.linalg.inv(np.asarray(posterior[1], dtype=np.float64))
            self._certify_later(plan, sur, (posterior[0], 0.5 * (info + info.T)),
                                starts[wet.able], members, step=step, db_step=db_step,
                                spacing=spacing, no_fly=wet.dry)  # fmt: skip
        else:  # another member certifies it, or no relaxation for this criterion
            why = "" if plan.criterion != "a_opt" or self.certify == "off" else (
                f"certified by {members[0]}")  # fmt: skip
            if self.certify == "off":
                why = "certify = off"
            self.certificates.append(_certificate(step, members, plan, error=why))
        return wet

    def _submit(self, job: Callable[[], None]) -> None:
        self._pool.submit(job)

    def close(self) -> None:
        """Wait for a certificate being computed (posted to the inbox), then stop the thread."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    def _certify_later(
        self, plan: StepPlan, sur: FieldSurrogate,
        prior: tuple[NDArray[np.float64], NDArray[np.float64]], starts: NDArray[np.int64],
        team: list[str], *, step: int, db_step: int, spacing: tuple[float, float],
        no_fly: NDArray[np.bool_],
    ) -> None:  # fmt: skip
        if self._busy:  # one at a time: the loop never queues up work it cannot keep up with
            self.certificates.append(_certificate(
                step, team, plan, error="not certified: the previous certificate was still running"))  # fmt: skip
            return
        self._busy = True
        settings = self._settings(certify=True)
        xi, info = np.array(prior[0], copy=True), np.array(prior[1], copy=True)
        st = np.array(starts, copy=True)
        dry = np.array(no_fly, copy=True)
        post: Callable[[str, Any], None] = self._post

        def job() -> None:
            try:
                done = certify_plan(plan, sur, (xi, info), st, settings, step=db_step,
                                    spacing=spacing, measurement=self.measurement,
                                    no_fly=dry)  # fmt: skip
                post("certificate", _certificate(step, team, done))
            except SwarmError as exc:  # the plan stands; the certificate says it failed
                log.warning("agent %s: step %d: no certificate: %s", self.id, step, exc)
                post("certificate", _certificate(step, team, plan, error=str(exc)))

        self._worker(job)

    def on_certificate(self, cert: PlanCertificate) -> None:
        """A certificate the worker computed (through the agent's inbox): the next may start."""
        self.certificates.append(cert)
        self._busy = False


def _certificate(step: int, team: list[str], plan: StepPlan, error: str = "") -> PlanCertificate:
    return PlanCertificate(
        step=int(step), team=tuple(team), method=plan.method, proven_optimal=plan.proven_optimal,
        value=float(plan.value), lower_bound=None if plan.lower_bound is None
        else float(plan.lower_bound), gap=None if plan.gap is None else float(plan.gap),
        bound_method=plan.bound_method, bound_s=float(plan.bound_s), plan_s=float(plan.plan_s),
        error=error,
    )  # fmt: skip
