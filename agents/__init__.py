"""The UAV agent process (planner loop, vehicle backends).

Thin for now: the agent's planners live in :mod:`swarm.routing` and
:mod:`swarm.geodesic`; the process arrives with the bus issue.
"""

__all__: list[str] = []
