"""Cost maps from flood maps (eq. 1 of the coverage paper).

``M(x) = d - alpha f(x) - beta w(x)`` with ``d = 1``: flooded land costs
``1 - alpha`` (0.1 by default), watercourses ``1 - beta`` (0.7), dry land 1.

Precedence where ``f`` and ``w`` overlap: eq. 1 read literally gives
``1 - alpha - beta`` (-0.2 with the defaults), which no Eikonal solver can
use. Here every cell belongs to exactly one class, in the order
**flooded > water > dry**: a cell marked both flooded and water costs
``1 - alpha``. (GFD maps never overlap after :mod:`swarm.geodesic.maps`
removes permanent water from ``f``; hand-made mask files can.)

No-data cells are dry by default (``nodata="dry"``, cost ``d``), or forbidden
(``nodata="forbidden"``, cost ``inf``: paths go around them). Every class cost
can also be set directly (``costs=``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from swarm.errors import CostMapError

__all__ = ["ClassCosts", "build_cost_map"]


@dataclass(frozen=True)
class ClassCosts:
    """Cost per metre of each cell class (> 0; ``inf`` = forbidden)."""

    dry: float = 1.0
    flooded: float = 0.1
    water: float = 0.7
    nodata: float = 1.0

    @classmethod
    def from_weights(
        cls,
        alpha: float = 0.9,
        beta: float = 0.3,
        *,
        nodata: Literal["dry", "forbidden"] = "dry",
    ) -> ClassCosts:
        """Class costs of eq. 1: ``1 - alpha`` flooded, ``1 - beta`` water, 1 dry."""
        for name, v in (("alpha", alpha), ("beta", beta)):
            if not np.isfinite(v):
                raise CostMapError(f"{name} must be finite, got {v}")
        if nodata not in ("dry", "forbidden"):
            raise CostMapError(f"nodata must be 'dry' or 'forbidden', got {nodata!r}")
        if 1.0 - alpha <= 0.0:
            raise CostMapError(
                f"alpha={alpha:g} gives flooded cost 1 - alpha = {1 - alpha:g} <= 0; need alpha < 1"
            )
        if 1.0 - beta <= 0.0:
            raise CostMapError(
                f"beta={beta:g} gives water cost 1 - beta = {1 - beta:g} <= 0; need beta < 1"
            )
        return cls(
            dry=1.0,
            flooded=1.0 - alpha,
            water=1.0 - beta,
            nodata=1.0 if nodata == "dry" else float("inf"),
        )

    def check(self) -> None:
        """Raise :class:`CostMapError` unless every class cost is > 0."""
        for name in ("dry", "flooded", "water", "nodata"):
            v = getattr(self, name)
            if not (v > 0.0) or np.isnan(v):
                raise CostMapError(f"cost of class {name!r} must be > 0 (inf = forbidden), got {v}")


def build_cost_map(
    flooded: NDArray[np.bool_],
    water: NDArray[np.bool_],
    nodata: NDArray[np.bool_] | None = None,
    costs: ClassCosts | None = None,
) -> NDArray[np.float64]:
    """Cost per metre of each cell, shape (rows, cols), float64.

    Parameters
    ----------
    flooded, water : ndarray of bool, shape (rows, cols)
        The masks f and w.
    nodata : ndarray of bool, optional
        No-data cells.
    costs : ClassCosts, optional
        Defaults to eq. 1 with alpha = 0.9, beta = 0.3, no-data as dry.
    """
    c = costs or ClassCosts()
    c.check()
    f = np.asarray(flooded, dtype=bool)
    w = np.asarray(water, dtype=bool)
    if f.shape != w.shape or f.ndim != 2:
        raise CostMapError(
            f"flooded and water masks must be 2-D and equal, got {f.shape}, {w.shape}"
        )
    m = np.full(f.shape, c.dry, dtype=np.float64)
    if nodata is not None:
        nd = np.asarray(nodata, dtype=bool)
        if nd.shape != f.shape:
            raise CostMapError(f"nodata mask shape {nd.shape} differs from {f.shape}")
        m[nd] = c.nodata
    m[w] = c.water
    m[f] = c.flooded  # flooded wins over water (documented precedence)
    return m
