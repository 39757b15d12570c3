"""Integration tests start real processes: compile the numba kernels once, before any of them.

On a fresh install every process would compile the planners and the
geodesic kernels itself, concurrently, for tens of seconds, and the
missions' first steps would pass before the agents are ready.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels() -> None:
    from swarm.sensing.warmup import warm_up

    warm_up()
