"""The flood model: terrain, rain, local-inertial shallow water, scenarios."""

from swarm.flood.model import Cloud, FloodResult, FloodSetup, flood_map, rain_rate, run_flood
from swarm.flood.scenario import PARAMETERS, PriorSpec, Scenario, bundled_scenarios, load_scenario
from swarm.flood.terrain import Terrain, canyon, load_dem

__all__ = [
    "PARAMETERS",
    "Cloud",
    "FloodResult",
    "FloodSetup",
    "PriorSpec",
    "Scenario",
    "Terrain",
    "bundled_scenarios",
    "canyon",
    "flood_map",
    "load_dem",
    "load_scenario",
    "rain_rate",
    "run_flood",
]
