"""Tests of packed estimates (:mod:`swarm.messages.packing`): round trip, precision, bad files."""

from __future__ import annotations

import hashlib
from typing import Any

import msgpack
import numpy as np
import pytest
import zstandard

from swarm.messages import DecodeError, FloodEstimate, MessageError, encode
from swarm.messages.packing import DRY_M, QUANTUM, pack_estimate, unpack_estimate

SHA = hashlib.sha256(b"db").hexdigest()
T, L, NY, NX, K = 5, 3, 30, 40, 2


def estimate(**kw: Any) -> FloodEstimate:
    """A smooth flood over a dry slope, with its local surrogate."""
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[0:NY, 0:NX]
    channel = np.exp(-(((xx - 20) / 4.0) ** 2))  # wet along column 20, dry far from it
    t = np.arange(T)[:, None, None]
    depth = (0.8 * channel * (1 + 0.1 * t) + 0.002 * rng.random((T, NY, NX))).astype(np.float32)
    vel = np.stack([1.5 * channel * np.ones_like(t), 0.2 * np.sin(yy / 5.0) + 0 * t], axis=-1)
    fields: dict[str, Any] = {
        "src": "ground", "seq": 9, "time": 1_700_000_000.0, "mission": "m", "version": 3,
        "database_sha256": SHA, "param_names": ("rain_rate", "manning"),
        "xi": np.array([0.3, -0.2]), "cov": np.array([[0.5, 0.1], [0.1, 0.4]]),
        "lower": np.array([-1.0, -2.0]), "upper": np.array([1.0, 1.5]), "first_step": 2,
        "depth": depth, "velocity": vel.astype(np.float32), "flooded": depth > 0.05,
        "n_measurements": 7, "credible_lower": np.array([-0.5, -0.9]),
        "credible_upper": np.array([0.9, 0.4]),
        "local_jacobian": (0.05 * rng.normal(size=(L, NY, NX, 3, K))).astype(np.float32),
        "local_error": (0.02 + 0.01 * rng.random((L, NY, NX, 3))).astype(np.float32),
    }  # fmt: skip
    fields.update(kw)
    return FloodEstimate(**fields)


def test_round_trip_within_half_a_step_and_dry_cells_zeroed() -> None:
    est = estimate()
    blob, unpacked = pack_estimate(est)
    back = unpack_estimate(blob, unpacked_bytes=unpacked)
    for name in ("src", "seq", "time", "mission", "version", "param_names", "first_step"):
        assert getattr(back, name) == getattr(est, name)
    for name in ("xi", "cov", "lower", "upper", "credible_lower", "credible_upper", "flooded"):
        assert np.array_equal(getattr(back, name), getattr(est, name)), name
    assert back.physical_mean is None and back.local_jacobian is not None
    wet = est.depth >= DRY_M
    step = QUANTUM["depth"]
    assert np.abs(back.depth - est.depth).max() <= step / 2 + 1e-6
    dv = np.abs(back.velocity - est.velocity)
    assert dv[wet].max() <= step / 2 + 1e-6
    assert (back.velocity[~wet] == 0).all() and (est.velocity[~wet] != 0).any()
    jac_wet = wet[:L]
    assert est.local_jacobian is not None and back.local_jacobian is not None
    assert np.abs(back.local_jacobian - est.local_jacobian)[jac_wet].max() <= step / 2 + 1e-6
    assert (back.local_jacobian[~jac_wet] == 0).all()
    assert est.local_error is not None and back.local_error is not None
    over = back.local_error - est.local_error
    assert over.min() >= -1e-6 and over.max() <= step + 1e-6  # rounded up, never down
    assert all(getattr(back, n).dtype == np.float32 for n in QUANTUM)


def test_dry_m_zero_keeps_every_cell_and_the_file_is_small() -> None:
    est = estimate()
    blob, _ = pack_estimate(est, dry_m=0.0)
    back = unpack_estimate(blob, unpacked_bytes=pack_estimate(est, dry_m=0.0)[1])
    assert np.abs(back.velocity - est.velocity).max() <= 0.0005 + 1e-6
    assert len(pack_estimate(est)[0]) < len(encode(est)) / 4


def test_an_estimate_without_the_surrogate_packs() -> None:
    est = estimate(local_jacobian=None, local_error=None)
    blob, n = pack_estimate(est)
    back = unpack_estimate(blob, unpacked_bytes=n)
    assert back.local_jacobian is None and back.local_error is None


def test_pack_refuses_bad_settings_and_values_beyond_the_grid() -> None:
    with pytest.raises(MessageError, match="dry_m"):
        pack_estimate(estimate(), dry_m=-1.0)
    huge = np.full((T, NY, NX), 3e6, dtype=np.float32)
    with pytest.raises(MessageError, match="depth"):
        pack_estimate(estimate(depth=huge, flooded=huge > 0))


def _reject(blob: bytes, unpacked: int, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        unpack_estimate(blob, unpacked_bytes=unpacked)
    assert info.value.reason == reason, str(info.value)


def _repack(outer: Any) -> tuple[bytes, int]:
    raw = msgpack.packb(outer, use_bin_type=True)
    return zstandard.ZstdCompressor().compress(raw), len(raw)


def _outer() -> dict[str, Any]:
    blob, _ = pack_estimate(estimate())
    out: dict[str, Any] = msgpack.unpackb(zstandard.ZstdDecompressor().decompress(blob))
    return out


def test_bad_files_raise_decode_error_only() -> None:
    blob, n = pack_estimate(estimate())
    _reject(b"not zstd at all", n, "packing")
    _reject(blob, n + 1, "packing")  # not the announced size: refused before inflating
    _reject(blob[: len(blob) // 2], n, "packing")  # truncated
    garbage = zstandard.ZstdCompressor().compress(b"\xc1\xc1")
    _reject(garbage, 2, "not_msgpack")
    no_size = zstandard.ZstdCompressor(write_content_size=False).compress(b"x" * 100)
    _reject(no_size, 100, "packing")
    outer = _outer()
    _reject(*_repack({**outer, "format": "zstd-q9"}), "packing")
    _reject(*_repack({**outer, "extra": 1}), "packing")
    _reject(*_repack([1, 2]), "packing")
    body = outer["estimate"]
    bad_step = {**body, "depth": {**body["depth"], "step": -1.0}}
    _reject(*_repack({**outer, "estimate": bad_step}), "packing")
    short = {**body, "velocity": {**body["velocity"], "data": body["velocity"]["data"][:-2]}}
    _reject(*_repack({**outer, "estimate": short}), "packing")
    wide = {**body, "depth": {**body["depth"], "dtype": "<f8"}}
    _reject(*_repack({**outer, "estimate": wide}), "packing")
    huge = {**body, "depth": {**body["depth"], "shape": [2**20, 2**20]}}
    _reject(*_repack({**outer, "estimate": huge}), "too_large")
    _reject(*_repack({**outer, "estimate": {**body, "version": 0}}), "value")
    _reject(*_repack({**outer, "estimate": {**body, "type": "agent_state"}}), "type")
    missing = {k: v for k, v in body.items() if k != "xi"}
    _reject(*_repack({**outer, "estimate": missing}), "field")
    other = {**body, "depth": {**body["depth"], "shape": [T, NY, NX + 1]}}
    _reject(*_repack({**outer, "estimate": other}), "packing")  # data length
