"""The hidden truth and the drifters in it (:class:`World`).

Truth
    The world's flood is one run of the flood model at parameters drawn from
    the priors, never sent to the ground or the agents. By default it is not
    the ground's model: it runs on a finer grid with a perturbed rain field
    (:mod:`swarm.world.truth`, ``TruthSpec(kind="model-error")``);
    ``TruthSpec(kind="same-model")`` runs the scenario's model on its grid.
    ``grid`` is the scenario's (map) grid, the one agents and the ground use;
    ``truth_grid`` the grid of the hidden fields ``vx``, ``vy``, ``depth``.

Time
    Mission time ``tau`` (s) runs from the start of planning step 0. Planning
    step ``s`` covers flood time ``(T[first + s] - step_s, T[first + s]]``
    where ``T`` are the database's output times (the flood model's output
    steps), so a drifter read at the end of step ``s`` sees the flow the
    database holds for step ``first + s``. Between output times the flow and
    the depth are linear in time (zero at flood time 0, before the rain); in
    space they are bilinear between the truth grid's cell centres (beyond the
    outer centres, the edge cells' values).

Drifters
    A drifter dropped at ``(x, y)`` at mission time ``tau0`` moves with the
    true depth-averaged velocity (classical RK4, ``dt_s`` steps) while it
    floats: where the true depth at its position at the start of a step is
    ``draft_m`` or more. Shallower, it is grounded and stays put until the
    water at its position rises to the draft again (dropped on ground
    shallower than the draft, it is grounded from the start). It floats off
    the map where the water leaves it (beyond the edge the flow is the edge
    cells', held constant). Its GPS fixes have errors uniform in
    ``[-gps_error_m, gps_error_m]`` per axis, fixed per (drifter, time) so a
    read repeated after an outage gives the same answer; the velocity over a
    read window of ``w`` seconds is the difference of its two end fixes over
    ``w``, with the bound ``2 gps_error_m / w`` per axis (0.05 m/s for the
    defaults, 0.25 m over 10 s). Its pressure sensor reads the true depth at
    its position at the end of the window plus a Gaussian error of SD
    ``depth_error_m``, fixed per (seed, drifter, time) in the same way (so it
    may read below zero on dry ground). A read is ``stranded`` when the
    drifter was grounded at either end of the window or at any step inside
    it: its velocity then says nothing about the flow.
"""

from __future__ import annotations

import bisect
import math
import zlib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm.errors import InputError, SwarmError
from swarm.flood.scenario import Scenario
from swarm.world.truth import TruthSpec

__all__ = ["Drifter", "DrifterRead", "World", "WorldError", "hidden_parameters"]


class WorldError(SwarmError):
    """A read the world cannot answer (a window before the drop, an unknown drifter)."""


def hidden_parameters(seed: int, k: int) -> NDArray[np.float64]:
    """The world's parameters in prior standard deviations, drawn from the priors by ``seed``.

    Clipped to +-2.5 SD, so a truth far in a tail does not make the flood
    model leave its valid range.
    """
    return np.clip(np.random.default_rng([seed, 7]).standard_normal(k), -2.5, 2.5)


@dataclass
class Drifter:
    """A drifter in the world; ``track`` holds (mission s, x m, y m), grown on demand."""

    drifter_id: str
    agent: str
    dropped_at_s: float
    x0_m: float
    y0_m: float
    track: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class DrifterRead:
    """What a read of a drifter over ``[t0_s, t1_s]`` gives.

    Attributes
    ----------
    drifter_id : str
    t0_s, t1_s : float
        The read window, mission s.
    x_m, y_m : float
        Mean of the two GPS fixes, m (local frame).
    velocity : (float, float)
        Difference of the fixes over the window, m/s (east, south).
    error_bound : (float, float)
        Bound of the velocity's GPS error per axis, m/s.
    depth_m : float
        The pressure sensor's depth at ``t1_s``, m: the true depth at the
        drifter plus a Gaussian error (may be < 0 on dry ground).
    depth_error_m : float
        SD of that error, m.
    stranded : bool
        Grounded (true depth below the draft) at some point of the window:
        the velocity says nothing about the flow.
    """

    drifter_id: str
    t0_s: float
    t1_s: float
    x_m: float
    y_m: float
    velocity: tuple[float, float]
    error_bound: tuple[float, float]
    depth_m: float
    depth_error_m: float
    stranded: bool


class World:
    """The hidden flood and its drifters (module docstring).

    Parameters
    ----------
    scenario : str or Scenario
        A bundled scenario name, a scenario file, or a parsed scenario.
    xi : array_like (k,)
        The hidden parameters, prior standard deviations.
    truth : TruthSpec, optional
        How the hidden flood differs from the scenario's model; default
        ``TruthSpec()`` (model error: a finer grid, a perturbed rain field).
    first_step : int
        Database step of planning step 0.
    gps_error_m : float
        Bound of a drifter's GPS error per axis, m (> 0).
    dt_s : float
        Time step of the drifter integration, s (> 0).
    seed : int
        Seed of the GPS and depth errors and of the truth's rain perturbation.
    draft_m : float
        Depth a drifter needs to float, m (>= 0; 0: it always floats).
    depth_error_m : float
        SD of a drifter's depth reading, m (>= 0).

    Attributes
    ----------
    grid : GridInfo
        The scenario's (map) grid, the agents' and the ground's: :meth:`cell_of`
        and the map's extent (``grid.contains_m``) use it.
    truth_grid : GridInfo
        The grid of ``vx``, ``vy``, ``depth`` (same extent).
    vx, vy, depth : ndarray (T + 1, ny, nx)
        The hidden fields on ``truth_grid`` at flood times ``times_s`` (the
        first all zero, at flood time 0); ``ny, nx`` and ``dx, dy`` (m) are
        that grid's shape and cell size.

    Raises
    ------
    InputError
        Parameters of the wrong length, a bad step, error, draft or truth value.
    """

    def __init__(
        self,
        scenario: str | Scenario,
        xi: NDArray[np.float64],
        *,
        truth: TruthSpec | None = None,
        first_step: int = 0,
        gps_error_m: float = 0.25,
        dt_s: float = 2.0,
        seed: int = 0,
        draft_m: float = 0.05,
        depth_error_m: float = 0.02,
    ) -> None:
        from swarm.flood.model import run_flood
        from swarm.flood.scenario import load_scenario
        from swarm.pce.build import scenario_grid
        from swarm.world.truth import truth_grid, truth_setup

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.scenario = sc
        self.xi = np.asarray(xi, dtype=np.float64)
        if self.xi.shape != (len(sc.priors),):
            raise InputError(f"xi: expected {len(sc.priors)} parameters, got {self.xi.shape}")
        if not gps_error_m > 0 or not dt_s > 0:
            raise InputError("gps_error_m and dt_s must be > 0")
        for name, v in (("draft_m", draft_m), ("depth_error_m", depth_error_m)):
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be finite and >= 0 m, got {v}")
        self.truth = TruthSpec() if truth is None else truth
        if not isinstance(self.truth, TruthSpec):
            raise InputError(f"truth must be a TruthSpec, got {type(self.truth).__name__}")
        mean = np.array([p.mean for p in sc.priors])
        std = np.array([p.std for p in sc.priors])
        self.params = mean + std * self.xi
        self.seed = int(seed)
        res = run_flood(truth_setup(sc, self.params, self.truth, self.seed))
        n = res.vx.shape[0]
        if not 0 <= first_step < n:
            raise InputError(f"first_step {first_step}: the scenario has {n} output steps")
        self.first_step = int(first_step)
        self.step_s = float(sc.output_dt_s)
        self.times_s = np.concatenate([[0.0], self.step_s * np.arange(1, n + 1)])
        self._times = [float(v) for v in self.times_s]
        # (T + 1, 3, ny, nx): vx, vy, depth at each flood time, flood time 0 all zero; one
        # slice gives all three at a point (the arrays below are views of it)
        self._fields = np.zeros((n + 1, 3, *res.vx.shape[1:]))
        for k, f in enumerate((res.vx, res.vy, res.depth)):
            self._fields[1:, k] = f
        self.vx = self._fields[:, 0]
        self.vy = self._fields[:, 1]
        self.depth = self._fields[:, 2]
        self.ny, self.nx = self.vx.shape[1:]
        self.grid = scenario_grid(sc)
        self.truth_grid = truth_grid(sc, self.truth)
        self.dx, self.dy = self.truth_grid.spacing
        self.gps_error_m = float(gps_error_m)
        self.dt_s = float(dt_s)
        self.draft_m = float(draft_m)
        self.depth_error_m = float(depth_error_m)
        self.drifters: dict[str, Drifter] = {}

    # ------------------------------------------------------------------ time and flow
    def flood_time(self, mission_s: float) -> float:
        """Flood-model time (s) at mission time ``mission_s``."""
        return float(self._times[self.first_step + 1] - self.step_s + mission_s)

    def _sample(self, mission_s: float, x_m: float, y_m: float) -> NDArray[np.float64]:
        """(vx m/s, vy m/s, depth m) at a point and mission time: bilinear in space on the
        truth grid (clamped to the outer cell centres), linear in time."""
        times = self._times  # scalar work in plain floats: this runs 4 times per RK4 step
        t = min(max(self.flood_time(mission_s), 0.0), times[-1])
        i = min(max(bisect.bisect_left(times, t) - 1, 0), len(times) - 2)
        a = (t - times[i]) / (times[i + 1] - times[i])
        fy, fx = self.truth_grid.fractional_cell(x_m, y_m)
        fx = min(max(fx, 0.0), self.nx - 1.0)
        fy = min(max(fy, 0.0), self.ny - 1.0)
        c0, r0 = min(int(fx), self.nx - 2), min(int(fy), self.ny - 2)
        u, v = fx - c0, fy - r0
        q = self._fields[i : i + 2, :, r0 : r0 + 2, c0 : c0 + 2]  # (time, field, row, col)
        e = (1 - u) * q[..., 0] + u * q[..., 1]
        s = (1 - v) * e[..., 0] + v * e[..., 1]
        return (1 - a) * s[0] + a * s[1]

    def velocity(self, mission_s: float, x_m: float, y_m: float) -> tuple[float, float]:
        """True velocity (m/s east, south) at a point and mission time."""
        f = self._sample(mission_s, x_m, y_m)
        return float(f[0]), float(f[1])

    def depth_at(self, mission_s: float, x_m: float, y_m: float) -> float:
        """True depth (m) at a point and mission time."""
        return float(self._sample(mission_s, x_m, y_m)[2])

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the cell holding a point (clipped to the map)."""
        return self.grid.cell_of(x_m, y_m)

    # ------------------------------------------------------------------ drifters
    def drop(
        self, drifter_id: str, agent: str, x_m: float, y_m: float, mission_s: float
    ) -> Drifter:
        """Put a drifter in the water (idempotent by id: a repeated drop changes nothing)."""
        d = self.drifters.get(drifter_id)
        if d is not None:
            return d
        if not self.grid.contains_m(x_m, y_m):
            raise WorldError(f"drifter {drifter_id}: dropped off the map at ({x_m:.0f}, {y_m:.0f})")
        d = Drifter(drifter_id, agent, float(mission_s), float(x_m), float(y_m))
        d.track.append((float(mission_s), float(x_m), float(y_m)))
        self.drifters[drifter_id] = d
        return d

    def _afloat(self, mission_s: float, x_m: float, y_m: float) -> bool:
        return bool(self._sample(mission_s, x_m, y_m)[2] >= self.draft_m)

    def _advance(self, d: Drifter, until_s: float) -> None:
        t, x, y = d.track[-1]
        while t < until_s - 1e-9:
            h = min(self.dt_s, until_s - t)
            k1 = self._sample(t, x, y)
            if k1[2] >= self.draft_m:  # afloat: RK4 with the flow; else grounded, it stays
                k2 = self._sample(t + h / 2, x + h / 2 * k1[0], y + h / 2 * k1[1])
                k3 = self._sample(t + h / 2, x + h / 2 * k2[0], y + h / 2 * k2[1])
                k4 = self._sample(t + h, x + h * k3[0], y + h * k3[1])
                x = float(x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]))
                y = float(y + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))
            t += h
            d.track.append((t, x, y))

    def position(self, drifter_id: str, mission_s: float) -> tuple[float, float]:
        """True position of a drifter at a mission time (its track, grown as needed)."""
        d = self._drifter(drifter_id)
        if mission_s < d.dropped_at_s:
            raise WorldError(
                f"drifter {drifter_id}: time {mission_s:.1f} s is before its drop at "
                f"{d.dropped_at_s:.1f} s"
            )
        self._advance(d, mission_s)
        ts = np.array([p[0] for p in d.track])
        i = int(np.clip(np.searchsorted(ts, mission_s) - 1, 0, len(ts) - 1))
        j = min(i + 1, len(ts) - 1)
        if j == i or ts[j] == ts[i]:
            return d.track[i][1], d.track[i][2]
        a = (mission_s - ts[i]) / (ts[j] - ts[i])
        return (
            (1 - a) * d.track[i][1] + a * d.track[j][1],
            (1 - a) * d.track[i][2] + a * d.track[j][2],
        )

    def _drifter(self, drifter_id: str) -> Drifter:
        d = self.drifters.get(drifter_id)
        if d is None:
            raise WorldError(f"drifter {drifter_id}: never dropped")
        return d

    def _noise(self, drifter_id: str, mission_s: float, *tag: int) -> np.random.Generator:
        """The generator of a sensor's error, fixed by (seed, drifter, time to the ms, tag)."""
        key = [self.seed, zlib.crc32(drifter_id.encode()), round(mission_s * 1000), *tag]
        return np.random.default_rng(key)

    def _gps(self, drifter_id: str, mission_s: float) -> tuple[float, float]:
        """A GPS fix: the true position plus an error fixed by (seed, drifter, time)."""
        x, y = self.position(drifter_id, mission_s)
        e = self._noise(drifter_id, mission_s).uniform(-self.gps_error_m, self.gps_error_m, 2)
        return x + float(e[0]), y + float(e[1])

    def _stranded(self, d: Drifter, t0: float, t1: float) -> bool:
        """Whether the drifter was grounded at ``t0``, ``t1`` or a track point between."""
        ends = [(t, *self.position(d.drifter_id, t)) for t in (t0, t1)]
        inside = [p for p in d.track if t0 < p[0] < t1]
        return not all(self._afloat(t, x, y) for t, x, y in ends + inside)

    def read(self, drifter_id: str, t1_s: float, window_s: float = 10.0) -> DrifterRead:
        """The drifter's velocity from its GPS fixes at ``t1_s - window_s`` and ``t1_s``,
        its depth reading at ``t1_s``, and whether it was stranded in the window.

        Raises
        ------
        WorldError
            An unknown drifter, or a window that starts before the drop.
        InputError
            ``window_s`` is not > 0.
        """
        if not window_s > 0:
            raise InputError(f"window_s: {window_s} is not > 0")
        d = self._drifter(drifter_id)
        t0 = t1_s - window_s
        if t0 < d.dropped_at_s - 1e-3:  # reads are keyed by the millisecond
            raise WorldError(
                f"drifter {drifter_id}: read window [{t0:.1f}, {t1_s:.1f}] s starts before "
                f"its drop at {d.dropped_at_s:.1f} s"
            )
        x0, y0 = self._gps(drifter_id, t0)
        x1, y1 = self._gps(drifter_id, t1_s)
        bound = 2.0 * self.gps_error_m / window_s
        depth = self.depth_at(t1_s, *self.position(drifter_id, t1_s))
        depth += float(self._noise(drifter_id, t1_s, 1).normal(0.0, self.depth_error_m))
        return DrifterRead(
            drifter_id=drifter_id, t0_s=t0, t1_s=float(t1_s),
            x_m=0.5 * (x0 + x1), y_m=0.5 * (y0 + y1),
            velocity=((x1 - x0) / window_s, (y1 - y0) / window_s),
            error_bound=(bound, bound), depth_m=depth, depth_error_m=self.depth_error_m,
            stranded=self._stranded(d, max(t0, d.dropped_at_s), float(t1_s)),
        )  # fmt: skip
