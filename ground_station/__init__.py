"""The ground-station process (flood model, estimator, store, dashboard).

Thin for now: the coverage planner lives in :mod:`swarm`; the ground process
arrives with the bus issue.
"""

__all__: list[str] = []
