"""The flood kernel's numerical helpers."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm.flood._kernels import fast_cbrt


@njit(cache=False)
def _roots(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = fast_cbrt(x[i])
    return out


def test_fast_cube_root_is_exact_to_round_off() -> None:
    rng = np.random.default_rng(7)
    x = np.exp(rng.uniform(np.log(1e-90), np.log(1e90), 200_000))
    x = np.concatenate([x, [1e-4, 1.0, 8.0, 27.0, 0.001, 2.0**-60, 3.0]])
    rel = np.abs(_roots(x) / np.cbrt(x) - 1.0)
    assert rel.max() < 1e-14
    assert _roots(np.array([8.0, 27.0]))[0] == 2.0
