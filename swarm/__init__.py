"""floodswarm: a swarm of small UAVs sensing a flood together.

Sub-packages:

- :mod:`swarm.geodesic`: flood maps, cost maps (eq. 1), fast-sweeping Eikonal solver, geodesic paths.
- :mod:`swarm.routing`: TSP (exact and heuristic), continuous-TSP coverage planner, mission files.
"""

from swarm.errors import SwarmError

__all__ = ["SwarmError", "__version__"]
__version__ = "0.1.0"
