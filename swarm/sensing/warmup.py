"""Compile the planners' numba kernels before a mission needs them.

The kernels are cached on disk (``cache=True``), but the first run on a
fresh install compiles them: tens of seconds on 2 cores, which would stall
an agent's first planning steps (the exact planner, and the Eikonal solver
and path backtracking of the geodesic legs). :func:`warm_up` plans once on a tiny
synthetic problem; with a warm cache it takes well under a second.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

__all__ = ["warm_up"]


def warm_up() -> float:
    """Run the planners once: exact 2 x 2, greedy, a geodesic leg and an extended one.

    Returns the seconds taken.
    """
    from swarm.routing.legs import extend_leg, plan_leg
    from swarm.sensing.select import plan_drops, plan_two_step_exact

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    field = rng.normal(size=(2, 12, 12, 2, 4))

    def rows(step: int, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        return field[step, cells[:, 0], cells[:, 1]]

    common = dict(first_step=0, radius_m=45.0, spacing=(10.0, 10.0), shape=(12, 12), k=4)
    starts = np.array([[2, 2], [8, 9]])
    plan_two_step_exact(rows, starts, prior_info=np.eye(4) * 2.0, **common)  # type: ignore[arg-type]
    plan_drops(rows, starts, horizon=2, **common)  # type: ignore[arg-type]
    flooded = np.zeros((12, 12), dtype=bool)
    flooded[3:5, 1:11] = True
    plan_leg(flooded, (8, 1), (8, 10), (10.0, 10.0), budget_m=200.0)  # Eikonal + backtracking
    # many sources at once and the coverage marks of the leg extension: 7 s to compile, which
    # stalled every agent's first extended leg (and, in containers, the whole mission)
    extend_leg(flooded, (8, 1), (8, 10), (10.0, 10.0), budget_m=400.0, max_via=2)
    return time.perf_counter() - t0
