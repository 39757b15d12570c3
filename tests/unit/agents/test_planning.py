"""The agent's planning step: plan at once, the team's first member certifies (cvxpy or fw)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.flight import run_inline
from agents.planning import StepPlanner
from swarm.sensing.measurement import MeasurementModel
from tests.unit.sensing.test_plan_step import RADIUS, SPACING, _prior, _surrogate

TEAM = ["uav1", "uav2", "uav3"]
STARTS = np.array([[2, 2], [6, 9], [9, 3]], dtype=np.int64)


def _posterior(seed: int) -> tuple[Any, Any]:
    """The prior of test_plan_step as the (mean, covariance) the planner takes."""
    xi, info = _prior(seed)
    return xi, np.linalg.inv(info)


def _planner(agent: str, certify: str, posted: list[tuple[str, Any]], worker: Any = run_inline):
    return StepPlanner(
        agent, horizon=2, criterion="a_opt", radius_m=RADIUS, min_separation_m=0.0,
        measurement=MeasurementModel(), certify=certify, worker=worker,
        post=lambda kind, msg: posted.append((kind, msg)),
    )  # fmt: skip


@pytest.mark.parametrize("certify", ["cvxpy", "fw"])
def test_the_first_member_certifies_a_greedy_plan(certify: str) -> None:
    sur, prior = _surrogate(1), _posterior(5)
    posted: list[tuple[str, Any]] = []
    first = _planner("uav1", certify, posted)
    plan = first.solve(sur, prior, STARTS, TEAM, step=3, db_step=0, spacing=SPACING).plan
    assert plan is not None
    assert plan.method == "greedy" and not plan.proven_optimal and plan.gap is None
    # the certificate comes back through the inbox (here: inline), not into the plan
    ((kind, cert),) = posted
    assert kind == "certificate" and first.certificates == []
    first.on_certificate(cert)
    assert cert.step == 3 and cert.team == tuple(TEAM) and cert.error == ""
    assert cert.bound_method is not None and cert.bound_method.startswith(certify)
    assert cert.lower_bound is not None and cert.lower_bound <= cert.value
    assert cert.gap is not None and cert.gap >= 0.0
    # another member plans the same cells and leaves the certificate to uav1
    other_posted: list[tuple[str, Any]] = []
    other = _planner("uav2", certify, other_posted)
    again = other.solve(sur, prior, STARTS, TEAM, step=3, db_step=0, spacing=SPACING).plan
    assert again is not None
    np.testing.assert_array_equal(again.cells, plan.cells)
    assert other_posted == [] and other.certificates[0].error == "certified by uav1"


def test_proven_plans_need_no_certificate_and_off_is_off() -> None:
    sur, prior = _surrogate(1), _posterior(5)
    posted: list[tuple[str, Any]] = []
    p = _planner("uav1", "cvxpy", posted)
    plan = p.solve(sur, prior, STARTS[:2], TEAM[:2], step=0, db_step=0, spacing=SPACING).plan
    assert plan is not None
    assert plan.proven_optimal and posted == []
    assert p.certificates[0].proven_optimal and p.certificates[0].gap == 0.0
    off = _planner("uav1", "off", posted)
    off.solve(sur, prior, STARTS, TEAM, step=0, db_step=0, spacing=SPACING)
    assert posted == [] and off.certificates[0].error == "certify = off"


def test_one_certificate_at_a_time() -> None:
    sur, prior = _surrogate(1), _posterior(5)
    jobs: list[Any] = []
    posted: list[tuple[str, Any]] = []
    p = _planner("uav1", "fw", posted, worker=jobs.append)  # jobs held: still "running"
    p.solve(sur, prior, STARTS, TEAM, step=0, db_step=0, spacing=SPACING)
    p.solve(sur, prior, STARTS, TEAM, step=1, db_step=0, spacing=SPACING)
    assert len(jobs) == 1
    assert "previous certificate was still running" in p.certificates[0].error
    jobs[0]()
    p.on_certificate(posted[0][1])
    p.solve(sur, prior, STARTS, TEAM, step=2, db_step=0, spacing=SPACING)
    assert len(jobs) == 2
