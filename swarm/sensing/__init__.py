"""Informative drifter drops and inverse modelling (the PCE paper, IV.B-E).

This session: reachable sets, design criteria, the least-squares and
set-membership estimators. Joint trajectory selection comes next.
"""

from swarm.sensing.design import CRITERIA, criterion, information
from swarm.sensing.estimate import Estimate, MembershipBounds, least_squares, set_membership
from swarm.sensing.reachable import reach_radius_m, reachable_cells

__all__ = [
    "CRITERIA",
    "Estimate",
    "MembershipBounds",
    "criterion",
    "information",
    "least_squares",
    "reach_radius_m",
    "reachable_cells",
    "set_membership",
]
