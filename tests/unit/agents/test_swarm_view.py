"""The agent's view of the swarm: where each member is planned from."""

from __future__ import annotations

import numpy as np

from agents.swarm_view import SwarmView
from swarm.pce.database import GridInfo

GRID = GridInfo(ny=50, nx=50, dx_m=40.0, dy_m=30.0, crs="", origin=(0.0, 0.0))


def test_a_uav_moved_without_a_drop_is_planned_from_where_the_plan_moved_it() -> None:
    view = SwarmView("uav1")
    view.origins["uav2"] = (1730.0, 460.0)  # cell (15, 43), far from water
    assert view.position("uav2", 15, (0, 0), GRID) == (15, 43)
    # the team's plan at step 15: uav1 drops (able), uav2 has no water in reach and moves
    team = ["uav1", "uav2"]
    view.note_moves(team, 15, np.array([True, False]), np.array([[20, 20], [18, 36]]))
    assert view.position("uav2", 15, (0, 0), GRID) == (15, 43)  # not before that step
    assert view.position("uav2", 16, (0, 0), GRID) == (18, 36)
    # the next plan moves it on, then it drops: the latest of moves and drops wins
    view.note_moves(team, 16, np.array([True, False]), np.array([[21, 21], [20, 29]]))
    assert view.position("uav2", 17, (0, 0), GRID) == (20, 29)
    view.hear_drop("uav2", 17, (20, 27))
    assert view.position("uav2", 18, (0, 0), GRID) == (20, 27)
    # an able member's move is its drop cell, which comes with its drop event: not noted
    assert "uav1" not in view.moves
    # for itself too: a move without a drop replaces its own last cell
    view.note_moves(["uav1"], 18, np.array([False]), np.array([[5, 5]]))
    assert view.position("uav1", 19, (20, 20), GRID) == (5, 5)
    assert view.position("uav1", 18, (20, 20), GRID) == (20, 20)
