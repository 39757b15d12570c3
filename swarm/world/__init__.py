"""The simulated world of ``swarm sim``: the hidden flood, drifter physics, sensor noise.

Simulation only. :class:`~swarm.world.model.World` holds the truth, one run
of the flood model at parameters drawn from the priors and never sent to the
ground or the agents; by default with model error against the ground's model
(a finer grid, a perturbed rain field: :mod:`swarm.world.truth`). Drifters
dropped in it advect with the true flow where it is deep enough to float them;
reading a drifter gives its GPS track with bounded errors and its depth
reading. :mod:`swarm.app.world` serves it on the bus (``swarm world``).
"""

from swarm.world.model import Drifter, DrifterRead, World, WorldError, hidden_parameters
from swarm.world.truth import TruthSpec, gaussian_random_field, truth_grid, truth_setup

__all__ = [
    "Drifter",
    "DrifterRead",
    "TruthSpec",
    "World",
    "WorldError",
    "gaussian_random_field",
    "hidden_parameters",
    "truth_grid",
    "truth_setup",
]
