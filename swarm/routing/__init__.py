"""TSP (exact and heuristic), the continuous-TSP coverage planner, budgeted and
multi-UAV coverage, and mission files.

Submodules import lazily where they pull in heavy dependencies (plots, HiGHS).
"""

from swarm.routing.coverage import CoveragePlan, Route, plan_coverage, sample_checkpoints
from swarm.routing.tsp import TourResult, solve_tsp, tour_length

__all__ = [
    "CoveragePlan",
    "Route",
    "TourResult",
    "plan_coverage",
    "sample_checkpoints",
    "solve_tsp",
    "tour_length",
]
