"""Flood-model benchmark: floodswarm against Landlab and ANUGA, in one run.

Every tool runs the same case: the bundled ``canyon`` scenario (2000 m x 1500 m
valley draining west, one static Gaussian cloud of 290 mm/h peak at
(1000 m, 750 m), spread 300 m, Manning 0.03, west edge open, the others
closed, 30 min) on an N x N grid, for each N in ``--sizes``. The inputs are
shared arrays: the same bed elevation at the same cell centres, the same
per-cell rain rate (the Gaussian evaluated at the cell centres, as our model
does), the same Manning coefficient.

Tools and how each takes the case:

``ours``
    :func:`swarm.flood.run_flood` (local-inertial, numba).
``landlab``
    ``OverlandFlow(steep_slopes=True)`` (de Almeida et al. 2012) on a
    (N + 2) x (N + 2) node grid: the N x N core nodes are our cells, the ring
    around them is boundary nodes, closed on the closed sides, fixed-value
    (depth ~0, bed extrapolated with the edge slope) on the open side.
``anuga``
    ANUGA (full shallow water, finite volumes, DE0) on a rectangular cross
    mesh of N x N rectangles (4 triangles each), so that the rectangle
    centres are our cell centres; elevation at the mesh vertices by bilinear
    interpolation of the same array (extrapolated to the outer edges),
    rain by a ``Rate_operator`` that gives each triangle the rate of the cell
    it lies in, Reflective boundaries on closed sides and Transmissive on
    open ones. Depth per cell (row ``anuga``): the mean of the centroid
    depths of the cell's 4 triangles, i.e. its water volume / area, as our
    finite-volume depth; row ``anuga-pt``: ANUGA's point interpolation
    ``height.get_values(interpolation_points=cell centres)``. Rows
    ``anuga-free`` and ``anuga-free-pt``: the same with the open sides as a
    free overfall (a Dirichlet edge with the stage 10 m below the lowest bed),
    which drains like Landlab's dry boundary nodes instead of backing up;
they are also compared with ``ours-overfall``: ours with the open sides as a
free overfall (``boundary = "overfall"``, the dry-bed Riemann flux).

Reported per tool and size: run time (setup and output sampling excluded;
median of ``--repeat`` runs after one warm-up run when a run takes under
30 s, else one run) and its ratio t_ours / t_tool, peak depth over the output
times (every 90 s) per cell, water left at the end over rain, and against
ours the relative L2 difference of the peak depth (over cells where either is
above 1 cm, normalised by the tool's) and the IoU of the flooded areas (peak
depth above 1 cm), also without the open-edge cells (``inner``), where the
tools' outflow conditions differ. Every tool runs on one thread
(``OMP_NUM_THREADS=1``, set by the script).

Needs ``pip install -r benchmarks/requirements-flood.txt``. Run:
``python benchmarks/bench_flood.py [--sizes 50 200] [--repeat 3] [--skip-anuga] [--json]``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib import metadata
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.flood import FloodSetup, canyon, load_scenario, run_flood

#: Flooded threshold on the peak depth, m.
WET_M = 0.01
#: A tool whose first run takes longer than this runs only once, s.
CHEAP_RUN_S = 30.0
#: Issue targets: grid size -> (our time per member, anchor times per tool), s.
TARGETS: dict[int, tuple[float, dict[str, float]]] = {
    50: (0.05, {"landlab": 0.087, "anuga": 4.5}),
    200: (1.5, {"landlab": 3.1, "anuga": 435.0}),
}
#: Issue target for agreement with ANUGA: rel. L2 of peak depth, flooded IoU.
ANUGA_L2_MAX = 0.10
ANUGA_IOU_MIN = 0.9

Array = NDArray[np.float64]


@dataclass
class ToolRun:
    """What one tool produced on one grid.

    Attributes
    ----------
    times_s : list of float
        Wall time of each timed run (setup excluded), s.
    setup_s : float
        Wall time of building the grid/mesh and fields in the last run, s.
    peak : ndarray (ny, nx)
        Peak depth over the output times, m, at our cell centres.
    storage_m3 : float
        Water on the grid at the end, m^3.
    alt_peaks : dict
        Label -> the peak depth sampled another way (ANUGA: at points).
    extra : dict
        Tool-specific diagnostics (JSON-serialisable).
    """

    times_s: list[float]
    setup_s: float
    peak: Array
    storage_m3: float
    alt_peaks: dict[str, Array] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def time_s(self) -> float:
        """Median run time, s."""
        return statistics.median(self.times_s)


@dataclass
class _Once:
    """One run's raw outcome (internal)."""

    run_s: float
    setup_s: float
    peak: Array
    storage_m3: float
    alt_peaks: dict[str, Array] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


def case(n: int) -> FloodSetup:
    """The bundled canyon scenario on an ``n`` x ``n`` grid (static cloud)."""
    sc = load_scenario("canyon")
    ny0, nx0 = sc.terrain.shape
    ter = canyon(n, n, length_x_m=nx0 * sc.terrain.dx, length_y_m=ny0 * sc.terrain.dy)
    base = sc.setup()
    if any(c.vx_m_s or c.vy_m_s for c in base.clouds):
        raise SystemExit("the benchmark compares static clouds only")
    if sc.infiltration_mm_h:
        raise SystemExit("the benchmark compares runs without infiltration only")
    return replace(base, z=ter.z, dx=ter.dx, dy=ter.dy, manning=sc.manning_default)


def rain_rate(setup: FloodSetup) -> Array:
    """Rain rate per cell (ny, nx), m/s: the clouds' Gaussians at the cell centres."""
    ny, nx = setup.z.shape
    xc = (np.arange(nx) + 0.5) * setup.dx
    yc = (np.arange(ny) + 0.5) * setup.dy
    r = np.zeros((ny, nx))
    for c in setup.clouds:
        s2 = 2.0 * c.spread_m**2
        r += (
            c.rate_mm_h
            / 3.6e6
            * np.exp(-((yc[:, None] - c.y_m) ** 2) / s2)
            * np.exp(-((xc[None, :] - c.x_m) ** 2) / s2)
        )
    return r


def _output_times(setup: FloodSetup) -> Array:
    n_out = int(np.floor(setup.duration_s / setup.output_dt_s + 1e-9))
    return setup.output_dt_s * np.arange(1, n_out + 1, dtype=np.float64)


def _manning_grid(setup: FloodSetup) -> Array:
    return np.broadcast_to(np.asarray(setup.manning, dtype=float), setup.z.shape).copy()


# --------------------------------------------------------------------- ours
def _run_ours(setup: FloodSetup) -> _Once:
    t = time.perf_counter()
    res = run_flood(setup)
    run_s = time.perf_counter() - t
    area = setup.dx * setup.dy
    return _Once(
        run_s=run_s,
        setup_s=run_s - res.wall_s,
        peak=res.depth.max(axis=0),
        storage_m3=float(res.depth[-1].sum() * area),
        extra={
            "steps": res.steps,
            "rain_m3": res.budget["rain"],
            "outflow_m3": res.budget["outflow"],
            "mass_error": res.budget["mass_error"],
        },
    )


def _run_ours_overfall(setup: FloodSetup) -> _Once:
    """Ours with each open side a free overfall (``overfall``), the condition of
    ``anuga-free``: the two are compared with each other."""
    b = {side: ("overfall" if kind == "outflow" else kind) for side, kind in setup.boundary.items()}
    return _run_ours(replace(setup, boundary=b))


#: Tools also compared with another of ours than ``ours``: the same outflow condition.
ALSO_VS = {"anuga-free": "ours-overfall", "anuga-free-pt": "ours-overfall"}


# ------------------------------------------------------------------ landlab
def _run_landlab(setup: FloodSetup) -> _Once:
    from landlab import RasterModelGrid
    from landlab.components import OverlandFlow

    t0 = time.perf_counter()
    ny, nx = setup.z.shape
    b = setup.boundary
    # landlab rows grow northwards: flip ours (row 0 = north); one ring of
    # boundary nodes around the core nodes, which are our cells
    z = np.zeros((ny + 2, nx + 2))
    z[1:-1, 1:-1] = setup.z[::-1]
    # bed of an open side's boundary nodes: the edge slope continued outwards
    z[1:-1, 0] = 2.0 * z[1:-1, 1] - z[1:-1, 2]
    z[1:-1, -1] = 2.0 * z[1:-1, -2] - z[1:-1, -3]
    z[0, 1:-1] = 2.0 * z[1, 1:-1] - z[2, 1:-1]
    z[-1, 1:-1] = 2.0 * z[-2, 1:-1] - z[-3, 1:-1]
    grid = RasterModelGrid((ny + 2, nx + 2), xy_spacing=(setup.dx, setup.dy))
    grid.add_field("topographic__elevation", z.ravel(), at="node")
    grid.add_zeros("surface_water__depth", at="node")
    grid.set_closed_boundaries_at_grid_edges(
        right_is_closed=b.get("east", "closed") == "closed",
        top_is_closed=b.get("north", "closed") == "closed",
        left_is_closed=b.get("west", "closed") == "closed",
        bottom_is_closed=b.get("south", "closed") == "closed",
    )
    rain = np.zeros((ny + 2, nx + 2))
    rain[1:-1, 1:-1] = rain_rate(setup)[::-1]
    n_node = np.pad(_manning_grid(setup)[::-1], 1, mode="edge").ravel()
    n_link = grid.map_mean_of_link_nodes_to_link(n_node)
    of = OverlandFlow(
        grid,
        mannings_n=n_link,
        rainfall_intensity=rain.ravel(),
        steep_slopes=True,
    )
    # run_one_step(dt) sub-steps with its own adaptive step, calling
    # calc_time_step once per sub-step: count those calls as the step count
    steps = 0
    calc_time_step = of.calc_time_step

    def counted_time_step() -> float:
        nonlocal steps
        steps += 1
        return float(calc_time_step())

    of.calc_time_step = counted_time_step
    h = grid.at_node["surface_water__depth"]
    core = grid.core_nodes
    peak = np.zeros(core.size)
    t1 = time.perf_counter()
    t_prev = 0.0
    for t_out in _output_times(setup):
        of.run_one_step(dt=t_out - t_prev)
        t_prev = t_out
        np.maximum(peak, h[core], out=peak)
    run_s = time.perf_counter() - t1
    # core nodes are ordered row by row from the south
    peak_ours = peak.reshape(ny, nx)[::-1].copy()
    return _Once(
        run_s=run_s,
        setup_s=t1 - t0,
        peak=peak_ours,
        storage_m3=float(h[core].sum() * setup.dx * setup.dy),
        extra={"steps": steps},
    )


# -------------------------------------------------------------------- anuga
def _run_anuga_free(setup: FloodSetup) -> _Once:
    """ANUGA with a free overfall at the open edge(s) (see :func:`_run_anuga`)."""
    return _run_anuga(setup, outflow="free")


def _run_anuga(setup: FloodSetup, outflow: str = "transmissive") -> _Once:
    """ANUGA DE0 on the case. ``outflow``: ``transmissive`` copies the interior stage
    at the open edge (the water backs up there); ``free`` is a Dirichlet edge with the
    stage far below the bed, a free overfall into dry ground like Landlab's dry node."""
    import anuga
    from scipy.interpolate import RegularGridInterpolator

    t0 = time.perf_counter()
    ny, nx = setup.z.shape
    lx, ly = nx * setup.dx, ny * setup.dy
    domain = anuga.rectangular_cross_domain(nx, ny, len1=lx, len2=ly)
    domain.set_store(False)
    # ANUGA's y grows northwards; ours is measured from the north edge
    xc = (np.arange(nx) + 0.5) * setup.dx
    yc_s = (np.arange(ny) + 0.5) * setup.dy
    bed = RegularGridInterpolator(
        (yc_s, xc), setup.z[::-1], method="linear", bounds_error=False, fill_value=None
    )

    def elevation(x: Array, y: Array) -> Array:
        return np.asarray(bed(np.column_stack([np.asarray(y), np.asarray(x)])))

    domain.set_quantity("elevation", elevation, location="vertices")
    domain.set_quantity("stage", expression="elevation")
    # each triangle takes the values of the cell it lies in
    cen = domain.centroid_coordinates
    col = np.clip((cen[:, 0] / setup.dx).astype(np.int64), 0, nx - 1)
    row = np.clip(((ly - cen[:, 1]) / setup.dy).astype(np.int64), 0, ny - 1)
    cell = row * nx + col
    domain.set_quantity("friction", _manning_grid(setup).ravel()[cell].copy(), location="centroids")
    anuga.Rate_operator(domain, rate=rain_rate(setup).ravel()[cell].copy())
    bcs = {
        "closed": anuga.Reflective_boundary(domain),
        "outflow": anuga.Transmissive_boundary(domain)
        if outflow == "transmissive"
        else anuga.Dirichlet_boundary([float(setup.z.min()) - 10.0, 0.0, 0.0]),
    }
    sides = {"left": "west", "right": "east", "top": "north", "bottom": "south"}
    domain.set_boundary({tag: bcs[setup.boundary.get(s, "closed")] for tag, s in sides.items()})
    xx, yy = np.meshgrid(xc, ly - (np.arange(ny) + 0.5) * setup.dy)
    points = np.column_stack([xx.ravel(), yy.ravel()])
    # Depth per cell, two ways. Main: the mean of the centroid depths of the
    # cell's 4 equal triangles, i.e. the cell's water volume / area, which is
    # what our finite-volume depth is. Alternative: ANUGA's point
    # interpolation at the cell centre; that point is the vertex the 4
    # triangles share, and DE0 vertex values are per triangle (discontinuous),
    # so it takes one triangle's extrapolated value and is noisy at the
    # wet/dry edge. Interpolate the depth itself: stage minus a bed sampled
    # separately is wrong by metres on the walls (discontinuous elevation).
    height = domain.quantities["height"]
    counts = np.bincount(cell, minlength=ny * nx)
    peak = np.zeros(ny * nx)
    peak_pt = np.zeros(ny * nx)
    sample_s = 0.0
    out_times = _output_times(setup)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t1 = time.perf_counter()
        for t in domain.evolve(yieldstep=setup.output_dt_s, finaltime=out_times[-1]):
            if t <= 0.0:
                continue
            ts = time.perf_counter()
            d = np.bincount(cell, weights=height.centroid_values, minlength=ny * nx) / counts
            np.maximum(peak, d, out=peak)
            np.maximum(peak_pt, height.get_values(interpolation_points=points), out=peak_pt)
            sample_s += time.perf_counter() - ts
        run_s = time.perf_counter() - t1 - sample_s
    negative = [str(w.message) for w in caught if "negative cells" in str(w.message)]
    return _Once(
        run_s=run_s,
        setup_s=t1 - t0,
        peak=peak.reshape(ny, nx),
        storage_m3=float(domain.get_water_volume()),
        alt_peaks={"pt": peak_pt.reshape(ny, nx)},
        extra={
            "triangles": int(domain.number_of_triangles),
            "flow_algorithm": domain.get_flow_algorithm(),
            "omp_num_threads": int(anuga.get_omp_num_threads()),
            "sampling_s": sample_s,
            "negative_depth_warnings": len(negative),
            "first_negative_depth_warning": negative[0] if negative else "",
        },
    )


# ---------------------------------------------------------------- harness
def _timed(run: Callable[[FloodSetup], _Once], setup: FloodSetup, repeat: int) -> ToolRun:
    """Warm-up plus ``repeat`` timed runs, or one run if a run is expensive."""
    first = run(setup)
    runs = [first] if first.run_s > CHEAP_RUN_S else [run(setup) for _ in range(repeat)]
    last = runs[-1]
    return ToolRun(
        [r.run_s for r in runs],
        last.setup_s,
        last.peak,
        last.storage_m3,
        last.alt_peaks,
        last.extra,
    )


def _compare(tool: Array, ours: Array, keep: NDArray[np.bool_] | None = None) -> dict[str, float]:
    """Rel. L2 difference of peak depth (over cells wet in either) and flooded IoU.

    With ``keep`` (ny, nx), also both over the kept cells only (``*_inner``).
    """
    out: dict[str, float] = {}
    masks = {"": np.ones(tool.shape, dtype=bool)}
    if keep is not None:
        masks["_inner"] = keep
    for suffix, m in masks.items():
        a, b = (tool > WET_M) & m, (ours > WET_M) & m
        either = a | b
        norm = float(np.linalg.norm(tool[either]))
        diff = float(np.linalg.norm((tool - ours)[either]))
        out["rel_l2" + suffix] = diff / norm if norm > 0 else (0.0 if diff == 0 else float("inf"))
        out["iou" + suffix] = float((a & b).sum() / either.sum()) if either.any() else 1.0
    return out


def _inner(setup: FloodSetup) -> NDArray[np.bool_]:
    """Cells not on an open edge (where each tool's outflow condition differs)."""
    keep = np.ones(setup.z.shape, dtype=bool)
    b = setup.boundary
    if b.get("west", "closed") != "closed":
        keep[:, 0] = False
    if b.get("east", "closed") != "closed":
        keep[:, -1] = False
    if b.get("north", "closed") != "closed":
        keep[0, :] = False
    if b.get("south", "closed") != "closed":
        keep[-1, :] = False
    return keep


def _version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "not installed"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 200], help="grid sizes N (N x N)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs after the warm-up")
    ap.add_argument("--skip-anuga", action="store_true", help="do not run ANUGA")
    ap.add_argument("--skip-landlab", action="store_true", help="do not run Landlab")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args()
    if args.repeat < 1:
        raise SystemExit("--repeat must be >= 1")
    if any(n < 3 for n in args.sizes):
        raise SystemExit("--sizes must be >= 3")
    # one thread per tool, as ours runs serially: the OpenMP runtimes of
    # Landlab and ANUGA read this when they load (imported below)
    os.environ["OMP_NUM_THREADS"] = "1"

    tools: dict[str, Callable[[FloodSetup], _Once]] = {
        "ours": _run_ours,
        "ours-overfall": _run_ours_overfall,
    }
    skipped: dict[str, str] = {}
    for name, flag in (("landlab", args.skip_landlab), ("anuga", args.skip_anuga)):
        if flag:
            skipped[name] = "skipped by flag"
            continue
        try:
            # ANUGA prints its "no mpi4py" notice on stdout: keep --json clean
            with contextlib.redirect_stdout(sys.stderr):
                importlib.import_module(name)
        except ImportError as exc:
            skipped[name] = f"cannot import {name}: {exc}"
            continue
        tools[name] = _run_landlab if name == "landlab" else _run_anuga
        if name == "anuga":
            tools["anuga-free"] = _run_anuga_free

    result: dict[str, Any] = {
        "versions": {p: _version(p) for p in ("floodswarm", "numba", "landlab", "anuga")},
        "omp_num_threads": os.environ["OMP_NUM_THREADS"],
        "skipped": skipped,
        "sizes": {},
    }
    for n in args.sizes:
        setup = case(n)
        area = setup.dx * setup.dy
        keep = _inner(setup)
        rain_m3 = float(rain_rate(setup).sum() * area * _output_times(setup)[-1])
        runs = {name: _timed(fn, setup, args.repeat) for name, fn in tools.items()}
        ours = runs["ours"]
        per: dict[str, Any] = {"rain_m3": rain_m3, "tools": {}}
        for name, r in runs.items():
            peaks = {name: r.peak} | {f"{name}-{k}": p for k, p in r.alt_peaks.items()}
            for label, peak in peaks.items():
                per["tools"][label] = {
                    "time_s": r.time_s,
                    "times_s": r.times_s,
                    "setup_s": r.setup_s,
                    "ours_over_tool_time": ours.time_s / r.time_s,
                    "peak_max_m": float(peak.max()),
                    "flooded_km2": float((peak > WET_M).sum() * area / 1e6),
                    "storage_over_rain": r.storage_m3 / rain_m3,
                    "vs_ours": _compare(peak, ours.peak, keep),
                    **r.extra,
                }
                also = ALSO_VS.get(label)
                if also in runs:
                    per["tools"][label][f"vs_{also}"] = _compare(peak, runs[also].peak, keep)
        if "landlab" in runs and "anuga" in runs:
            per["landlab_vs_anuga"] = _compare(runs["landlab"].peak, runs["anuga"].peak, keep)
        result["sizes"][str(n)] = per

    if args.json:
        print(json.dumps(result, indent=2))
        return
    _print_report(result)


def _print_report(result: dict[str, Any]) -> None:
    print("versions:", ", ".join(f"{k} {v}" for k, v in result["versions"].items()))
    print(f"OMP_NUM_THREADS={result['omp_num_threads']}")
    for name, why in result["skipped"].items():
        print(f"{name}: {why}")
    print(
        f"{'grid':>7} {'tool':13} {'time/run s':>10} {'runs':>4} {'ours/tool':>9} "
        f"{'peak m':>7} {'flood km2':>9} {'stor/rain':>9} {'L2 vs ours':>10} {'IoU':>6} "
        f"{'L2 inner':>8} {'IoU inner':>9}"
    )
    for n, per in result["sizes"].items():
        for name, r in per["tools"].items():
            c = r["vs_ours"]
            print(
                f"{n + 'x' + n:>7} {name:13} {r['time_s']:10.3f} {len(r['times_s']):4d} "
                f"{r['ours_over_tool_time']:9.3f} {r['peak_max_m']:7.3f} {r['flooded_km2']:9.3f} "
                f"{r['storage_over_rain']:9.3f} {c['rel_l2']:10.3f} {c['iou']:6.3f} "
                f"{c['rel_l2_inner']:8.3f} {c['iou_inner']:9.3f}"
            )
        if "landlab_vs_anuga" in per:
            c = per["landlab_vs_anuga"]
            print(
                f"{'':7} landlab vs anuga: L2 {c['rel_l2']:.3f}, IoU {c['iou']:.3f}; "
                f"inner L2 {c['rel_l2_inner']:.3f}, IoU {c['iou_inner']:.3f}"
            )
    print(
        "inner: without the cells on the open edge(s), where the tools' outflow conditions differ"
    )
    print("targets (issue):")
    for n, per in result["sizes"].items():
        tgt = TARGETS.get(int(n))
        ours = per["tools"]["ours"]
        if tgt is not None:
            limit, anchors = tgt
            anchor = ", ".join(f"{k} {v:g} s" for k, v in anchors.items())
            ok = "ok" if ours["time_s"] <= limit else "MISSED"
            print(f"  {n}x{n}: ours {ours['time_s']:.3f} s <= {limit:g} s ({anchor}): {ok}")
        for label in ("anuga", "anuga-free"):
            an = per["tools"].get(label)
            if an is None:
                continue
            refs = [("ours", an["vs_ours"])]
            if ALSO_VS.get(label) and f"vs_{ALSO_VS[label]}" in an:
                refs.append((ALSO_VS[label], an[f"vs_{ALSO_VS[label]}"]))
            for ref, c in refs:
                for suffix, what in (("", "all cells"), ("_inner", "inner")):
                    l2, iou = c["rel_l2" + suffix], c["iou" + suffix]
                    ok = "ok" if l2 <= ANUGA_L2_MAX and iou >= ANUGA_IOU_MIN else "MISSED"
                    print(
                        f"  {n}x{n}: {ref} vs {label} ({what}) peak-depth L2 {l2:.3f} <= "
                        f"{ANUGA_L2_MAX:g}, IoU {iou:.3f} >= {ANUGA_IOU_MIN:g}: {ok}"
                    )


if __name__ == "__main__":
    main()
