"""Joint drop planning: exactness on small cases, constraints, criteria."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarm.errors import InputError
from swarm.sensing import criterion, plan_drops

SHAPE = (7, 7)
SPACING = (10.0, 10.0)
K = 3
FIELD = np.random.default_rng(7).normal(size=(4, *SHAPE, 2, K))


def _rows(step: int, cells: np.ndarray) -> np.ndarray:
    return FIELD[step, cells[:, 0], cells[:, 1]]


def _common(**kw: object) -> dict[str, object]:
    base: dict[str, object] = dict(
        horizon=2, first_step=0, radius_m=15.0, spacing=SPACING, shape=SHAPE, k=K, sigma_e=0.1
    )
    base.update(kw)
    return base


def _brute_force(starts: np.ndarray, crit: str) -> float:
    """Independent enumeration with swarm.sensing.criterion on stacked rows."""

    def nbrs(c: tuple[int, int]) -> list[tuple[int, int]]:
        out = []
        for r in range(SHAPE[0]):
            for q in range(SHAPE[1]):
                if np.hypot((r - c[0]) * 10.0, (q - c[1]) * 10.0) <= 15.0 + 1e-9:
                    out.append((r, q))
        return out

    paths = []
    for s0 in starts:
        ps = [(a, b) for a in nbrs(tuple(s0)) for b in nbrs(a)]
        paths.append(ps)
    best = np.inf
    for p1, p2 in itertools.product(*paths):
        if p1[0] == p2[0] or p1[1] == p2[1]:
            continue
        rows = np.vstack([FIELD[s, c[0], c[1]] for p in (p1, p2) for s, c in enumerate(p)])
        v = criterion(crit, rows, sigma_e=0.1, prior_info=np.eye(K) if crit != "paper" else None)
        best = min(best, v)
    return best


@pytest.mark.parametrize("crit", ["a_opt", "d_opt", "paper"])
def test_exhaustive_is_the_brute_force_optimum(crit: str) -> None:
    starts = np.array([[2, 2], [4, 4]])
    plan = plan_drops(_rows, starts, method="exhaustive", criterion=crit, **_common())  # type: ignore[arg-type]
    assert plan.value == pytest.approx(_brute_force(starts, crit), rel=1e-9)
    greedy = plan_drops(_rows, starts, method="greedy", criterion=crit, **_common())  # type: ignore[arg-type]
    assert greedy.value >= plan.value * (1 - 1e-12)


def test_plans_respect_reach_and_separation() -> None:
    starts = np.array([[2, 2], [2, 4], [4, 3]])
    for method in ("greedy", "exhaustive"):
        plan = plan_drops(
            _rows, starts, method=method, min_separation_m=15.0,
            **_common(horizon=2, radius_m=12.0),  # type: ignore[arg-type]
        )  # fmt: skip
        c = plan.cells
        assert c.shape == (3, 2, 2)
        for u in range(3):
            prev = starts[u]
            for s in range(2):
                assert np.hypot(*((c[u, s] - prev) * 10.0)) <= 12.0 + 1e-9
                prev = c[u, s]
        for s in range(2):
            for a, b in itertools.combinations(range(3), 2):
                assert np.hypot(*((c[a, s] - c[b, s]) * 10.0)) >= 15.0 - 1e-9


def test_past_information_changes_the_choice() -> None:
    starts = np.array([[3, 3]])
    fresh = plan_drops(_rows, starts, method="exhaustive", **_common())  # type: ignore[arg-type]
    known = np.diag([1e6, 1.0, 1.0])  # parameter 0 already pinned down
    informed = plan_drops(
        _rows,
        starts,
        method="exhaustive",
        prior_info=known,
        **_common(),  # type: ignore[arg-type]
    )
    assert informed.value < fresh.value


def test_bad_inputs() -> None:
    with pytest.raises(InputError, match="method"):
        plan_drops(_rows, np.array([[1, 1]]), method="magic", **_common())  # type: ignore[arg-type]
    with pytest.raises(InputError, match="criterion"):
        plan_drops(_rows, np.array([[1, 1]]), criterion="interval", **_common())  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"\(n, 2, 3\)"):
        plan_drops(lambda s, c: np.zeros((len(c), 3)), np.array([[1, 1]]), **_common())  # type: ignore[arg-type]


@pytest.mark.parametrize("starts", [[[2, 2], [4, 4]], [[1, 1], [5, 5]], [[3, 3], [3, 4]]])
def test_branch_and_bound_matches_exhaustive(starts: list[list[int]]) -> None:
    from swarm.sensing.select import plan_two_step_exact

    st = np.array(starts)
    kw = _common()
    kw.pop("horizon")
    exact = plan_two_step_exact(_rows, st, **kw)  # type: ignore[arg-type]
    full = plan_drops(_rows, st, method="exhaustive", **_common())  # type: ignore[arg-type]
    assert exact.value == pytest.approx(full.value, rel=1e-10)
    assert exact.method == "exact"
