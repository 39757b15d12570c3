"""Informative drifter drops and inverse modelling (the PCE paper, IV.B-E).

Reachable sets, design criteria, the least-squares and set-membership
estimators, and joint drop planning (exhaustive for small problems, greedy
with exchange moves otherwise).
"""

from swarm.sensing.design import CRITERIA, criterion, information
from swarm.sensing.estimate import Estimate, MembershipBounds, least_squares, set_membership
from swarm.sensing.reachable import reach_radius_m, reachable_cells
from swarm.sensing.select import DropPlan, plan_drops

__all__ = [
    "CRITERIA",
    "DropPlan",
    "Estimate",
    "MembershipBounds",
    "criterion",
    "information",
    "least_squares",
    "plan_drops",
    "reach_radius_m",
    "reachable_cells",
    "set_membership",
]
