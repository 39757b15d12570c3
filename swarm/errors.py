"""Error hierarchy of the ``swarm`` library.

::

    SwarmError                       base of every error the library raises on purpose
    ├── InputError                   bad input from a user: a file, a flag, a parameter
    │   ├── MapError                 a flood map that cannot be read or used
    │   └── CostMapError             a cost map that is not strictly positive, bad weights
    ├── GeodesicError                the Eikonal solver or path extraction failed
    └── RoutingError                 TSP, coverage or mission-file failures
        └── InfeasibleError          no tour or route satisfies the constraints

The command line turns every :class:`SwarmError` into one line on stderr and
exit code 2; anything else is a bug.
"""

from __future__ import annotations

__all__ = [
    "CostMapError",
    "GeodesicError",
    "InfeasibleError",
    "InputError",
    "MapError",
    "RoutingError",
    "SwarmError",
]


class SwarmError(Exception):
    """Base class of every error raised on purpose by ``swarm``."""


class InputError(SwarmError, ValueError):
    """Invalid input given by a user (file, flag, parameter)."""


class MapError(InputError):
    """A flood map that cannot be read, has the wrong bands, or is unusable."""


class CostMapError(InputError):
    """A cost map that would not be strictly positive, or bad class weights."""


class GeodesicError(SwarmError):
    """The Eikonal solver or the geodesic backtracking failed."""


class RoutingError(SwarmError):
    """TSP, coverage planning or mission-file failures."""


class InfeasibleError(RoutingError):
    """No tour or route satisfies the constraints (budget, start, vehicles)."""
