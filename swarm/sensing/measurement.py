"""What one drop measures, and how well: the planner's rows and their error.

A drifter dropped in cell c at database step t reports its velocity (vx, vy)
with an error uniform within +-``delta_m_s`` per component, so of standard
deviation ``sigma = delta / sqrt(3)``. The surrogate itself is off by
``sigma_model(t, c)`` (its hold-out error, :class:`~swarm.sensing.model.VelocitySurrogate`),
times ``model_error_scale`` (its errors are correlated between cells; 0 turns
the term off, as for a truth that is the surrogate). The planner works with
one error, ``sigma``: each row block is whitened to it,

    row = J(t, c) * sigma / sqrt(sigma^2 + (scale * sigma_model)^2),

so that R^T R / sigma^2 is the drop's information under both errors.

The water depth at the drifter (its pressure sensor, or the UAV's altimeter
over the water against the known bed), with a Gaussian error of standard
deviation ``depth_error_m`` (2 cm in the mission), is a third row of the same
drop, whitened to the same ``sigma`` by its own error and the depth
surrogate's:

    row_h = J_h(t, c) * sigma / sqrt(depth_error^2 + (scale * sigma_model_h)^2).

:meth:`MeasurementModel.rows` then returns (n, 3, k) and
:attr:`MeasurementModel.rows_per_drop` says 3. Velocities alone fix rain rate
and roughness only through about R^(2/3) / n (a ridge); the depth, which
grows with n, separates them. The planners take any number of rows per drop
(the exact 2 x 2 planner takes exactly 2, so
:func:`swarm.sensing.step.plan_step` uses it only then).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError
from swarm.sensing.model import FieldSurrogate

__all__ = ["MeasurementModel"]


@dataclass(frozen=True)
class MeasurementModel:
    """A drifter's velocity read: its error bound, and the weight of the surrogate's error.

    Parameters
    ----------
    delta_m_s : float
        Bound of the velocity error per component, m/s (uniform error); > 0.
        Default 0.05 m/s (the PCE paper's).
    model_error_scale : float
        Factor on the surrogate's per-cell error standard deviation; >= 0
        (0: the surrogate is taken as exact, rows are not down-weighted).
    depth_error_m : float or None
        Standard deviation of a depth read, m (> 0), or None: velocity only
        (the PCE paper). Depth rows need a database with a depth PCE.

    Raises
    ------
    InputError
        A bad ``delta_m_s`` or ``model_error_scale`` (the message names it).
    """

    delta_m_s: float = 0.05
    model_error_scale: float = 1.0
    depth_error_m: float | None = None

    def __post_init__(self) -> None:
        d = self.depth_error_m
        if d is not None and not (np.isfinite(d) and d > 0):
            raise InputError(f"depth_error_m must be finite and > 0 m (or None), got {d}")
        if not (np.isfinite(self.delta_m_s) and self.delta_m_s > 0):
            raise InputError(f"delta_m_s must be finite and > 0 m/s, got {self.delta_m_s}")
        if not (np.isfinite(self.model_error_scale) and self.model_error_scale >= 0):
            raise InputError(
                f"model_error_scale must be finite and >= 0, got {self.model_error_scale}"
            )

    @property
    def sigma_m_s(self) -> float:
        """Standard deviation of the velocity error, ``delta / sqrt(3)``, m/s."""
        return float(self.delta_m_s / np.sqrt(3.0))

    @property
    def rows_per_drop(self) -> int:
        """Rows one drop adds to the linear model: (c_x, c_y) and, with depth, c_h."""
        return 2 if self.depth_error_m is None else 3

    def model_sigma(
        self, surrogate: FieldSurrogate, step: int, cells: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """(n,) scaled surrogate error standard deviation at ``cells`` (n, 2), m/s."""
        return self.model_error_scale * surrogate.model_sigma(step, cells)

    def weigh(
        self,
        surrogate: FieldSurrogate,
        step: int,
        cells: NDArray[np.int64],
        jac: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Whiten velocity rows ``jac`` (n, 2, k) of ``cells`` (n, 2) at ``step`` to ``sigma``.

        Returns ``jac`` itself when ``model_error_scale`` is 0.
        """
        if self.model_error_scale == 0:
            return jac
        sn = self.sigma_m_s
        sm = self.model_sigma(surrogate, step, cells)
        return jac * (sn / np.sqrt(sn * sn + sm * sm))[:, None, None]

    def rows(
        self,
        surrogate: FieldSurrogate,
        xi: NDArray[np.float64],
        step: int,
        cells: NDArray[np.int64],
    ) -> NDArray[np.float64]:
        """(n, rows_per_drop, k) whitened rows of drops in ``cells`` (n, 2) at database ``step``.

        ``xi`` (k,) is the linearisation point (normalised parameters).
        """
        _, jac = surrogate.at(xi, step, cells)
        vel = self.weigh(surrogate, step, cells, jac)
        if self.depth_error_m is None:
            return vel
        _, jh = surrogate.depth_at(xi, step, cells)
        sd = self.depth_error_m
        sm = self.model_error_scale * surrogate.depth_model_sigma(step, cells)
        w = self.sigma_m_s / np.sqrt(sd * sd + sm * sm)
        return np.concatenate([vel, (jh * w[:, None])[:, None, :]], axis=1)
