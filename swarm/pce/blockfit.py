"""The database's fit and hold-out scores, one block of cells at a time.

Each cell's expansion is fitted from every member's outputs at that cell only,
and the hold-out errors are sums over cells, so :func:`fit_blocks` reads the
members (:class:`swarm.pce.members.MemberStore`, in memory or on disk) one
block of cells at a time and adds the sums up. Its memory is the coefficients
(float32, the database itself) and one block of every member, whatever the
ensemble's size: the whole Big Tujunga catchment (769,671 cells, 40 steps,
order 2: 5.5 GB of coefficients) built in 12.1 GB resident (docs/scale.md), where the
stacked ensemble alone would take 37 GB.

The scores are those of the hold-out members (relative L2 errors, as
:func:`swarm.pce.expansion.holdout_error` defines them): over all cells, over
the cells wet in every member at a step ("always wet") and over the wet/dry edge
(wet in some members only), where wet is deeper than the scenario's flood
threshold; the velocity also as a vector; and per cell and step, the RMS error
over the hold-out members, which the database stores as the surrogate's own error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from swarm.errors import InputError
from swarm.pce.expansion import HoldoutError, _as_xi, _design, _ratio, fit_pce, multi_indices
from swarm.pce.members import BLOCK_CELLS, MemberStore
from swarm.pce.reduced import ReductionScore, quantise, reduction_sums
from swarm.pce.sampling import Prior

__all__ = ["BlockFit", "drifter_water_of", "fit_blocks", "score_reduction_blocks"]

VARS = ("vx", "vy", "depth")


@dataclass
class _Sums:
    """Per-step sums of squared errors and squared values: all cells, edge, always wet."""

    steps: int
    e: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)

    def add(self, key: str, per_step: npt.NDArray[np.float64]) -> None:
        if key not in self.e:
            self.e[key] = np.zeros(self.steps)
        self.e[key] += per_step

    def ratio(self, num: str, den: str) -> npt.NDArray[np.float64]:
        return _ratio(self.e[num], self.e[den])

    def total(self, num: str, den: str) -> float:
        return float(_ratio(self.e[num].sum(), self.e[den].sum()))


@dataclass(frozen=True)
class BlockFit:
    """What :func:`fit_blocks` returns (the pieces of a :class:`~swarm.pce.CoefficientDatabase`)."""

    #: (P+1, T, *cells) float32 per variable
    coef: dict[str, npt.NDArray[np.float32]]
    indices: npt.NDArray[np.int64]
    #: per variable, the hold-out error with the wet/dry edge as its mask (empty without hold-out)
    holdout: dict[str, HoldoutError]
    overall: dict[str, float]
    always_wet: dict[str, float]
    wet_dry_edge: dict[str, float]
    per_step: dict[str, list[float]]
    #: (T, *cells) float32 per variable: RMS error over the hold-out members
    error_maps: dict[str, npt.NDArray[np.float32]]
    #: (T, *cells): where some training member has at least ``draft_m`` of water
    water: npt.NDArray[np.bool_]


def fit_blocks(
    train: MemberStore, xi: npt.ArrayLike, order: int, priors: Sequence[Prior], *,
    test: MemberStore | None = None, xi_test: npt.ArrayLike | None = None,
    flood_threshold_m: float, draft_m: float, block_cells: int = BLOCK_CELLS,
    progress: bool = False,
) -> BlockFit:  # fmt: skip
    """Fit every variable's expansion block by block; score it on ``test`` if given.

    ``train`` and ``test`` hold ``vx``, ``vy`` and ``depth`` of shape (T, ...) per
    member; ``xi`` and ``xi_test`` their standard-normal coordinates.
    """
    x = _as_xi(xi)
    _check_store(train, x.shape[0], "train")
    shape = train.shapes["vx"]
    if test is not None:
        if xi_test is None:
            raise InputError("fit_blocks: a test store needs its xi_test")
        _check_store(test, _as_xi(xi_test, x.shape[1]).shape[0], "test", shape)
    t, cells = shape[0], train.cells("vx")
    indices = multi_indices(x.shape[1], order)
    p1 = indices.shape[0]
    coef = {v: np.empty((p1, t, cells), dtype=np.float32) for v in VARS}
    water = np.zeros((t, cells), dtype=bool)
    scored = test is not None and xi_test is not None
    psi = _design(_as_xi(xi_test, x.shape[1]), indices) if xi_test is not None else None
    maps = {v: np.empty((t, cells), dtype=np.float32) for v in VARS} if scored else {}
    sums = _Sums(t)
    blocks = list(train.blocks(block_cells))
    for a, b in tqdm(blocks, desc="fit", unit="block", disable=not progress or len(blocks) < 2):
        ys = {v: train.block(v, a, b) for v in VARS}
        water[:, a:b] = _drifter_water(ys["depth"], draft_m)
        fitted = {v: fit_pce(x, ys[v], order, transform=priors).coef for v in VARS}
        for v in VARS:
            coef[v][:, :, a:b] = fitted[v]
        if scored:
            assert test is not None and psi is not None
            _score_block(fitted, ys["depth"], test, psi, a, b, flood_threshold_m, sums, maps)
    out = {v: c.reshape(p1, *shape) for v, c in coef.items()}
    water_out = water.reshape(shape)
    if not scored:
        return BlockFit(out, indices, {}, {}, {}, {}, {}, {}, water_out)
    holdout: dict[str, HoldoutError] = {}
    overall: dict[str, float] = {}
    wet: dict[str, float] = {}
    edge: dict[str, float] = {}
    per_step: dict[str, list[float]] = {}
    for v in VARS:
        holdout[v] = HoldoutError(
            overall=sums.total(f"{v}.num", f"{v}.den"), per_step=sums.ratio(f"{v}.num", f"{v}.den"),
            masked_overall=sums.total(f"{v}.edge.num", f"{v}.edge.den"),
            masked_per_step=sums.ratio(f"{v}.edge.num", f"{v}.edge.den"),
        )  # fmt: skip
        overall[v] = holdout[v].overall
        edge[v] = float(holdout[v].masked_overall)  # type: ignore[arg-type]
        wet[v] = sums.total(f"{v}.wet.num", f"{v}.wet.den")
        per_step[v] = [float(e) for e in holdout[v].per_step]
    overall["velocity"] = sums.total("velocity.num", "velocity.den")
    wet["velocity"] = sums.total("velocity.wet.num", "velocity.wet.den")
    edge["velocity"] = sums.total("velocity.edge.num", "velocity.edge.den")
    return BlockFit(
        out, indices, holdout, overall, wet, edge, per_step,
        {v: m.reshape(shape) for v, m in maps.items()}, water_out,
    )  # fmt: skip


def _drifter_water(depth: npt.NDArray[np.float64], draft_m: float) -> npt.NDArray[np.bool_]:
    """(T, C): where some member of the block ``depth`` (n, T, C) has ``draft_m`` of water."""
    return np.asarray((depth >= draft_m).any(axis=0))


def drifter_water_of(
    store: MemberStore, draft_m: float, *, block_cells: int = BLOCK_CELLS
) -> npt.NDArray[np.bool_]:
    """(T, ...): the drifter water of a store's members (the :attr:`BlockFit.water` of a
    fit of them), read a block at a time, for a reduction of an already fitted database."""
    shape = store.shapes["depth"]
    water = np.zeros((shape[0], store.cells("depth")), dtype=bool)
    for a, b in store.blocks(block_cells):
        water[:, a:b] = _drifter_water(store.block("depth", a, b), draft_m)
    return water.reshape(shape)


def _check_store(
    store: MemberStore, rows: int, name: str, shape: tuple[int, ...] | None = None
) -> None:
    """``store`` holds ``rows`` members of vx, vy and depth (of ``shape`` if given)."""
    missing = [v for v in VARS if v not in store.shapes]
    if missing:
        raise InputError(f"{name}: the members have no {', '.join(missing)}")
    if store.n != rows:
        raise InputError(f"{name}: {store.n} members but {rows} rows of xi")
    for v in VARS:
        if store.shapes[v] != (shape or store.shapes["vx"]):
            raise InputError(
                f"{name}: {v} of shape {store.shapes[v]}, expected {shape or store.shapes['vx']}"
            )


def _score_block(
    fitted: Mapping[str, npt.NDArray[np.float64]], train_depth: npt.NDArray[np.float64],
    test: MemberStore, psi: npt.NDArray[np.float64], a: int, b: int, thr: float,
    sums: _Sums, maps: dict[str, npt.NDArray[np.float32]],
) -> None:  # fmt: skip
    """Add one block's hold-out sums (and fill its error maps)."""
    zs = {v: test.block(v, a, b) for v in VARS}
    wet_train = train_depth > thr
    wet_test = zs["depth"] > thr
    wet_all = np.asarray(wet_train.all(axis=0) & wet_test.all(axis=0))  # (T, C)
    edge = np.asarray((wet_train.any(axis=0) | wet_test.any(axis=0)) & ~wet_all)
    diffs = {}
    for v in VARS:
        pred = np.tensordot(psi, fitted[v], axes=(1, 0))  # (n, T, C)
        diffs[v] = pred - zs[v]
        _add(sums, v, (diffs[v] ** 2).sum(axis=0), (zs[v] ** 2).sum(axis=0), wet_all, edge)
        maps[v][:, a:b] = np.sqrt(np.mean(diffs[v] ** 2, axis=0))
    num = (diffs["vx"] ** 2 + diffs["vy"] ** 2).sum(axis=0)
    den = (zs["vx"] ** 2 + zs["vy"] ** 2).sum(axis=0)
    _add(sums, "velocity", num, den, wet_all, edge)


def _add(
    sums: _Sums, key: str, num: npt.NDArray[np.float64], den: npt.NDArray[np.float64],
    wet_all: npt.NDArray[np.bool_], edge: npt.NDArray[np.bool_],
) -> None:  # fmt: skip
    sums.add(f"{key}.num", num.sum(axis=1))
    sums.add(f"{key}.den", den.sum(axis=1))
    for name, mask in (("wet", wet_all), ("edge", edge)):
        sums.add(f"{key}.{name}.num", np.where(mask, num, 0.0).sum(axis=1))
        sums.add(f"{key}.{name}.den", np.where(mask, den, 0.0).sum(axis=1))


def score_reduction_blocks(
    coef: Mapping[str, npt.NDArray[np.float32]], indices: npt.NDArray[np.int64],
    water: npt.NDArray[np.bool_], quanta: Mapping[str, float], test: MemberStore,
    xi_test: npt.ArrayLike, draft_m: float, *, block_cells: int = BLOCK_CELLS,
) -> ReductionScore:  # fmt: skip
    """:func:`swarm.pce.reduced.score_reduction` on a :class:`MemberStore`, block by block.

    The reduced coefficients are ``coef`` quantised by ``quanta`` inside ``water``
    ((T, ...) bool: the reduced database's kept cells) and zero outside, as
    :meth:`swarm.pce.reduced.ReducedDatabase.from_dense` stores them.
    """
    p1 = indices.shape[0]
    psi = _design(_as_xi(xi_test, indices.shape[1]), indices)
    t = water.shape[0]
    _check_store(test, psi.shape[0], "test", tuple(water.shape))
    for v in quanta:
        if coef[v].shape != (p1, *water.shape):
            raise InputError(f"coef[{v!r}]: shape {coef[v].shape}, expected {(p1, *water.shape)}")
    flat_water = water.reshape(t, -1)
    sums = {v: np.zeros(3) for v in quanta}
    for a, b in test.blocks(block_cells):
        own = test.block("depth", a, b) >= draft_m  # (n, T, C)
        keep = flat_water[:, a:b]
        for v, step in quanta.items():
            dense = coef[v].reshape(p1, t, -1)[:, :, a:b].astype(np.float64)
            reduced = np.where(keep, quantise(dense, step) * step, 0.0)
            ref = test.block(v, a, b)
            sums[v] += reduction_sums(
                np.tensordot(psi, dense, axes=(1, 0)), np.tensordot(psi, reduced, axes=(1, 0)),
                ref, own,
            )  # fmt: skip
    return ReductionScore.from_sums(sums)
