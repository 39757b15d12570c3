"""Tests of the wire schema (:mod:`swarm.messages`): round trips, every rejection, fuzzing."""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import warnings
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.errors import InputError, SwarmError
from swarm.messages import (
    DECODE_REASONS,
    MAX_ARRAY_ELEMENTS,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    WIRE_DTYPES,
    Ack,
    AgentState,
    DatabaseAnnounce,
    DatabaseChunk,
    DecodeError,
    DecodeStats,
    DrifterFix,
    DropEvent,
    EstimateAnnounce,
    EstimateChunk,
    FloodEstimate,
    Measurement,
    Message,
    MessageError,
    MissionClock,
    OperatorCommand,
    PlanIntent,
    decode,
    encode,
)

HDR: dict[str, Any] = {"src": "uav-1", "seq": 7, "time": 1_700_000_000.25, "mission": "m_1"}
SHA = hashlib.sha256(b"db").hexdigest()
T, NY, NX, K = 3, 4, 5, 2


def agent_state(**kw: Any) -> AgentState:
    fields: dict[str, Any] = {
        **HDR,
        "agent": "uav-1",
        "x_m": 120.5,
        "y_m": -30.0,
        "alt_m": 50.0,
        "vx_mps": 4.5,
        "vy_mps": -1.25,
        "battery": 0.8,
        "mode": "transit",
        "link": "relayed",
        "estimate_version": 3,
        "queue_depth": 2,
        "plan_step": 4,
        "lat_deg": 34.25,
        "lon_deg": -77.9,
        "relay": "uav-2",
        "command": "hold",
    }
    return AgentState(**{**fields, **kw})


def plan_intent(**kw: Any) -> PlanIntent:
    fields: dict[str, Any] = {
        **HDR,
        "agent": "uav-1",
        "estimate_version": 3,
        "first_step": 5,
        "cells": np.array([[1, 2], [3, 4], [10, 0]], dtype=np.int32),
        "drop_times": np.array([1.7e9, 1.7e9 + 90, 1.7e9 + 180]),
        "route": np.array([[10.0, 20.0], [35.5, 42.0], [80.0, 41.0]], dtype=np.float32),
    }
    return PlanIntent(**{**fields, **kw})


def drop_event(**kw: Any) -> DropEvent:
    fields: dict[str, Any] = {
        **HDR,
        "drop_id": "uav-1-3",
        "drifter_id": "d17",
        "agent": "uav-1",
        "step": 2,
        "x_m": 10.0,
        "y_m": 20.0,
        "cell": (3, 4),
        "dropped_at": 1.7e9,
    }
    return DropEvent(**{**fields, **kw})


def measurement(**kw: Any) -> Measurement:
    fields: dict[str, Any] = {
        **HDR,
        "measurement_id": "uav-1-3-m0",
        "drop_id": "uav-1-3",
        "drifter_id": "d17",
        "agent": "uav-1",
        "step": 3,
        "cell": (5, 6),
        "x_m": 11.0,
        "y_m": 22.0,
        "velocity": (0.3, -0.1),
        "error_bound": (0.05, 0.05),
        "measured_at": 1.7e9 + 60,
    }
    return Measurement(**{**fields, **kw})


def ack(**kw: Any) -> Ack:
    fields: dict[str, Any] = {
        **HDR,
        "agent": "uav-1",
        "kind": "drop",
        "ids": ("uav-1-1", "uav-1-2"),
    }
    return Ack(**{**fields, **kw})


def estimate(**kw: Any) -> FloodEstimate:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(K, K))
    fields: dict[str, Any] = {
        **HDR,
        "version": 2,
        "database_sha256": SHA,
        "param_names": ("manning_n", "rain_rate"),
        "xi": np.array([0.1, -0.4]),
        "cov": a @ a.T,
        "lower": np.array([-1.0, -2.0]),
        "upper": np.array([1.0, 0.5]),
        "first_step": 4,
        "depth": rng.random((T, NY, NX), dtype=np.float32),
        "velocity": rng.normal(size=(T, NY, NX, 2)).astype(np.float32),
        "flooded": rng.random((T, NY, NX)) > 0.5,
        "n_measurements": 6,
        "physical_mean": np.array([0.035, 20.0]),
        "physical_std": np.array([0.01, 5.0]),
    }
    return FloodEstimate(**{**fields, **kw})


def announce(**kw: Any) -> DatabaseAnnounce:
    fields: dict[str, Any] = {
        **HDR,
        "sha256": SHA,
        "size_bytes": 10_000,
        "chunk_size": 4096,
        "n_chunks": 3,
        "version": 1,
    }
    return DatabaseAnnounce(**{**fields, **kw})


def est_announce(**kw: Any) -> EstimateAnnounce:
    fields: dict[str, Any] = {
        **HDR, "version": 4, "database_sha256": SHA, "n_measurements": 12,
        "encoding": "zstd-q1", "sha256": SHA, "size_bytes": 600_000,
        "unpacked_bytes": 9_000_000, "chunk_size": 262_144, "n_chunks": 3,
    }  # fmt: skip
    return EstimateAnnounce(**{**fields, **kw})


def est_chunk(**kw: Any) -> EstimateChunk:
    data = kw.pop("data", b"packed estimate bytes")
    return EstimateChunk.of(data, **{**HDR, "sha256": SHA, "index": 0, "n_chunks": 3, **kw})


def chunk(**kw: Any) -> DatabaseChunk:
    data = kw.pop("data", b"\x00\x01chunk bytes\xff")
    fields: dict[str, Any] = {
        **HDR,
        "sha256": SHA,
        "index": 1,
        "n_chunks": 3,
        "data": data,
        "chunk_sha256": hashlib.sha256(data).hexdigest() if isinstance(data, bytes) else SHA,
    }
    return DatabaseChunk(**{**fields, **kw})


def clock(**kw: Any) -> MissionClock:
    fields: dict[str, Any] = {
        **HDR, "epoch": 1.7e9, "time_scale": 30.0, "step_s": 90.0, "first_step": 0, "steps": 20,
    }  # fmt: skip
    return MissionClock(**{**fields, **kw})


def fix(**kw: Any) -> DrifterFix:
    fields: dict[str, Any] = {
        **HDR, "drifter_id": "uav1-s0", "t0_s": 80.0, "t1_s": 90.0, "x_m": 120.0, "y_m": 45.0,
        "velocity": (0.3, -0.1), "error_bound": (0.05, 0.05),
    }  # fmt: skip
    return DrifterFix(**{**fields, **kw})


def command(**kw: Any) -> OperatorCommand:
    fields: dict[str, Any] = {
        **HDR, "command_id": "op-1", "action": "recall", "agents": ("uav-1",), "operator": "jo",
    }  # fmt: skip
    return OperatorCommand(**{**fields, **kw})


FACTORIES: dict[type[Message], Callable[..., Message]] = {
    OperatorCommand: command,
    AgentState: agent_state,
    PlanIntent: plan_intent,
    DropEvent: drop_event,
    Measurement: measurement,
    Ack: ack,
    FloodEstimate: estimate,
    DatabaseAnnounce: announce,
    DatabaseChunk: chunk,
    EstimateAnnounce: est_announce,
    EstimateChunk: est_chunk,
    MissionClock: clock,
    DrifterFix: fix,
}

#: Extra variants: optional fields absent, other accepted dtypes, empty arrays.
VARIANTS: list[Message] = [
    *(f() for f in FACTORIES.values()),
    agent_state(
        lat_deg=None,
        lon_deg=None,
        mode="landed",
        link="lost",
        battery=0,
        seq=0,
        relay=None,
        command=None,
    ),
    plan_intent(route=None),
    command(agents=(), action="hold"),
    plan_intent(cells=np.zeros((0, 2), dtype=np.int64), drop_times=np.zeros(0, dtype=np.float64)),
    plan_intent(cells=np.array([[0, 1]], dtype=np.uint8), drop_times=np.array([1.0])),
    estimate(physical_mean=None, physical_std=None),
    estimate(flooded=np.ones((T, NY, NX), dtype=np.uint8)),
    ack(kind="measurement", ids=("a",)),
    measurement(depth_m=0.12, depth_error_m=0.02, stranded=True),
    fix(depth_m=-0.01, depth_error_m=0.02, stranded=False),
    estimate(
        credible_lower=np.array([-0.5, -1.0]),
        credible_upper=np.array([0.7, 0.2]),
        local_jacobian=np.ones((1, NY, NX, 3, K), dtype=np.float32),
        local_error=np.full((1, NY, NX, 3), 0.01, dtype=np.float32),
    ),
]


def payload_dict(msg: Message) -> dict[str, Any]:
    out: dict[str, Any] = msgpack.unpackb(encode(msg), raw=False)
    return out


def pack(body: Any) -> bytes:
    out: bytes = msgpack.packb(body, use_bin_type=True)
    return out


def reject(payload: bytes, reason: str, expected: type[Message] | None = None, **kw: Any) -> None:
    with pytest.raises(DecodeError) as info:
        decode(payload, expected, **kw)
    assert info.value.reason == reason, str(info.value)


# ----------------------------------------------------------------------------- round trips


def test_every_message_type_has_a_factory() -> None:
    assert set(FACTORIES) == set(MESSAGE_TYPES.values())
    assert {c.TAG for c in FACTORIES} == set(MESSAGE_TYPES)


@pytest.mark.parametrize("msg", VARIANTS, ids=lambda m: type(m).__name__)
def test_round_trip(msg: Message) -> None:
    payload = encode(msg)
    for back in (decode(payload), decode(payload, type(msg)), type(msg).from_bytes(payload)):
        assert type(back) is type(msg)
        assert back == msg
        for f in dataclasses.fields(msg):
            a, b = getattr(msg, f.name), getattr(back, f.name)
            if isinstance(a, np.ndarray):
                assert b.dtype == a.dtype and b.shape == a.shape
                np.testing.assert_array_equal(b, a)
                assert not b.flags.writeable
            else:
                assert type(b) is type(a) and b == a, f.name
    assert msg.to_bytes() == payload
    assert encode(decode(payload)) == payload


def test_wire_layout() -> None:
    body = payload_dict(estimate())
    assert body["type"] == "flood_estimate" and body["schema"] == SCHEMA_VERSION
    assert body["src"] == HDR["src"] and body["seq"] == HDR["seq"]
    assert body["depth"]["dtype"] == "<f4" and body["depth"]["shape"] == [T, NY, NX]
    assert len(body["depth"]["data"]) == T * NY * NX * 4
    assert body["flooded"]["dtype"] == "|b1"
    assert body["velocity"]["shape"] == [T, NY, NX, 2]
    assert body["param_names"] == ["manning_n", "rain_rate"]
    assert payload_dict(drop_event())["cell"] == [3, 4]


def test_constructor_normalises_inputs() -> None:
    m = plan_intent(cells=[[1, 2]], drop_times=[5])  # lists, an int time
    assert m.cells.dtype == np.int64 and m.cells.shape == (1, 2)
    assert m.drop_times.dtype == np.float64 and m.drop_times[0] == 5.0
    s = agent_state(x_m=np.float32(1.5), seq=np.int64(3), battery=1)
    assert type(s.x_m) is float and type(s.seq) is int and s.battery == 1.0
    big = np.arange(T * NY * NX, dtype=">f4").reshape(T, NY, NX)
    e = estimate(depth=big, velocity=np.zeros((T, NY, NX, 2)))  # big-endian, float64
    assert e.depth.dtype == np.dtype("<f4") and e.velocity.dtype == np.float32
    np.testing.assert_array_equal(e.depth, big)
    src = np.array([[1, 2]], dtype=np.int32)
    p = plan_intent(cells=src, drop_times=[1.0])
    assert not p.cells.flags.writeable and src.flags.writeable
    with pytest.raises(ValueError):
        p.cells[0, 0] = 9
    assert measurement(velocity=[1, 2]).velocity == (1.0, 2.0)


def test_messages_are_frozen_and_compare_by_value() -> None:
    s = agent_state()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seq = 9  # type: ignore[misc]
    assert s == agent_state() and s != agent_state(seq=8) and s != drop_event()
    assert estimate() == estimate()
    assert estimate() != estimate(depth=np.zeros((T, NY, NX), np.float32))
    assert estimate() != estimate(flooded=estimate().flooded.astype(np.uint8))  # dtype differs
    with pytest.raises(TypeError):
        hash(s)


def test_chunk_of_computes_the_hash() -> None:
    c = DatabaseChunk.of(b"abc", **HDR, sha256=SHA, index=0, n_chunks=1)
    assert c.chunk_sha256 == hashlib.sha256(b"abc").hexdigest()
    assert decode(encode(c), DatabaseChunk) == c


# ----------------------------------------------------------------------------- construction errors


@pytest.mark.parametrize(
    ("build", "reason", "field"),
    [
        (lambda: agent_state(src="a/b"), "value", "src"),
        (lambda: agent_state(mission="m*"), "value", "mission"),
        (lambda: agent_state(src=""), "value", "src"),
        (lambda: agent_state(src="x" * 65), "value", "src"),
        (lambda: agent_state(seq=-1), "value", "seq"),
        (lambda: agent_state(seq=2**63), "value", "seq"),
        (lambda: agent_state(seq=True), "field", "seq"),
        (lambda: agent_state(seq=1.0), "field", "seq"),
        (lambda: agent_state(time=math.nan), "value", "time"),
        (lambda: agent_state(time=-1.0), "value", "time"),
        (lambda: agent_state(x_m=math.inf), "value", "x_m"),
        (lambda: agent_state(x_m="1"), "field", "x_m"),
        (lambda: agent_state(battery=1.01), "value", "battery"),
        (lambda: agent_state(mode="fly"), "value", "mode"),
        (lambda: agent_state(link=None), "field", "link"),
        (lambda: agent_state(lat_deg=91.0), "value", "lat_deg"),
        (lambda: plan_intent(cells=np.array([[1.5, 2.0]])), "array", "cells"),
        (lambda: plan_intent(cells=np.array([[-1, 2]])), "value", "cells"),
        (lambda: plan_intent(cells=np.zeros((2, 3), int)), "array", "cells"),
        (lambda: plan_intent(cells=np.zeros(2, int)), "array", "cells"),
        (lambda: plan_intent(drop_times=np.array([1.0, np.nan, 2.0])), "value", "drop_times"),
        (lambda: plan_intent(drop_times=np.array([1, 2])), "array", None),
        (lambda: plan_intent(cells="abc"), "array", "cells"),
        (
            lambda: plan_intent(cells=np.zeros((1025, 2), int), drop_times=np.ones(1025)),
            "too_large",
            None,
        ),
        (lambda: drop_event(drop_id="a b"), "value", "drop_id"),
        (lambda: drop_event(cell=(1,)), "value", "cell"),
        (lambda: drop_event(cell=(1, -2)), "value", "cell"),
        (lambda: measurement(error_bound=(0.1, 0.0)), "value", "error_bound"),
        (lambda: ack(ids=()), "value", "ids"),
        (lambda: ack(ids=("a", "a")), "value", "ids"),
        (lambda: ack(ids=tuple(f"i{n}" for n in range(1025))), "too_large", "ids"),
        (lambda: ack(kind="plan"), "value", "kind"),
        (lambda: estimate(database_sha256=SHA.upper()), "value", "database_sha256"),
        (lambda: estimate(cov=np.array([[1.0, 0.5], [0.4, 1.0]])), "value", None),
        (lambda: estimate(lower=np.array([2.0, -2.0])), "value", None),
        (lambda: estimate(xi=np.zeros(3)), "array", None),
        (lambda: estimate(param_names=("a",)), "array", None),
        (lambda: estimate(depth=np.zeros((T, NY, NX + 1), np.float32)), "array", None),
        (lambda: estimate(depth=-np.ones((T, NY, NX), np.float32)), "value", "depth"),
        (lambda: estimate(flooded=np.zeros((T, NY, NX), np.int8)), "array", "flooded"),
        (lambda: estimate(physical_std=np.array([1.0, -1.0])), "value", "physical_std"),
        (lambda: estimate(xi=np.zeros(2, np.complex128)), "array", "xi"),
        (lambda: announce(n_chunks=2), "value", None),
        (lambda: announce(chunk_size=0), "value", "chunk_size"),
        (lambda: chunk(chunk_sha256=SHA), "value", None),
        (lambda: chunk(index=3), "value", None),
        (lambda: chunk(data=b""), "value", "data"),
        (lambda: chunk(data="text"), "field", "data"),
        (lambda: est_announce(n_chunks=2), "value", None),
        (lambda: est_announce(encoding="gzip"), "value", "encoding"),
        (lambda: est_announce(unpacked_bytes=65 << 20), "value", "unpacked_bytes"),
        (lambda: est_chunk(index=3), "value", None),
    ],
)
def test_invalid_values_raise_message_error(
    build: Callable[[], Message], reason: str, field: str | None
) -> None:
    with pytest.raises(MessageError) as info:
        build()
    assert isinstance(info.value, InputError)
    assert info.value.reason == reason, str(info.value)
    assert info.value.field == field
    if field is not None:
        assert field in str(info.value)


def test_encode_refuses_what_a_receiver_would_drop(monkeypatch: pytest.MonkeyPatch) -> None:
    msg = agent_state()
    monkeypatch.setattr(AgentState, "MAX_BYTES", 100)
    with pytest.raises(MessageError) as info:
        encode(msg)
    assert info.value.reason == "too_large"
    base = Message(**HDR)
    with pytest.raises(MessageError) as info:
        encode(base)
    assert info.value.reason == "type"


# ----------------------------------------------------------------------------- decode rejections


def mutate(msg: Message, **changes: Any) -> bytes:
    body = payload_dict(msg)
    for k, v in changes.items():
        if v is _DELETE:
            del body[k]
        else:
            body[k] = v
    return pack(body)


_DELETE = object()


def array_wire(dtype: str, shape: list[Any], data: bytes) -> dict[str, Any]:
    return {"dtype": dtype, "shape": shape, "data": data}


def test_rejects_oversized_payloads() -> None:
    good = encode(agent_state())
    reject(good, "too_large", max_bytes=len(good) - 1)
    reject(good + b"\x00" * 5000, "too_large", AgentState)  # over the type's MAX_BYTES
    padded = mutate(agent_state(), mode="x" * 5000)  # too big for an AgentState
    reject(padded, "too_large")
    reject(pack([1] * 5000), "too_large")  # a list over the unpacker's limit
    reject(pack({str(i): i for i in range(100)}), "too_large")  # a map over the limit
    assert decode(good, max_bytes=len(good)) == agent_state()


def test_rejects_what_is_not_msgpack() -> None:
    good = encode(agent_state())
    for payload in (b"", b"\xc1", good[:-1], good[: len(good) // 2], good + b"\x00"):
        reject(payload, "not_msgpack")
    reject(b"\xd9\x02\xff\xfe", "not_msgpack")  # a string that is not UTF-8
    reject(msgpack.packb(msgpack.ExtType(1, b"x")), "not_msgpack")  # extension types
    reject(b"\x91" * 3000 + b"\x01", "not_msgpack")  # nested too deep
    reject("a string", "not_msgpack")  # type: ignore[arg-type]


def test_rejects_bad_schema_and_type() -> None:
    msg = agent_state()
    reject(pack([1, 2]), "schema")
    reject(pack(5), "schema")
    reject(mutate(msg, schema=SCHEMA_VERSION + 1), "schema")
    reject(mutate(msg, schema=_DELETE), "schema")
    reject(mutate(msg, schema="1"), "schema")
    reject(mutate(msg, schema=True), "schema")
    reject(mutate(msg, type="nonsense"), "type")
    reject(mutate(msg, type=_DELETE), "type")
    reject(mutate(msg, type=["agent_state"]), "type")
    reject(encode(msg), "type", DropEvent)
    with pytest.raises(DecodeError) as info:
        DropEvent.from_bytes(encode(msg))
    assert info.value.msg_type == "agent_state"


def test_rejects_missing_unknown_and_mistyped_fields() -> None:
    msg = agent_state()
    reject(mutate(msg, battery=_DELETE), "field")
    reject(mutate(msg, src=_DELETE), "field")
    reject(mutate(msg, extra=1), "field")
    body: dict[Any, Any] = payload_dict(msg)
    body[b"src"] = b"x"  # a bytes key
    reject(pack(body), "field")
    reject(mutate(msg, seq="7"), "field")
    reject(mutate(msg, seq=True), "field")
    reject(mutate(msg, x_m=None), "field")
    reject(mutate(msg, mode=3), "field")
    reject(mutate(drop_event(), cell={"r": 1}), "field")
    reject(mutate(chunk(), data="text"), "field")
    # optional fields may be absent (defaults)
    assert decode(mutate(msg, lat_deg=_DELETE, lon_deg=_DELETE)) == agent_state(
        lat_deg=None, lon_deg=None
    )
    with pytest.raises(DecodeError) as info:
        decode(mutate(msg, battery=_DELETE))
    assert info.value.field == "battery" and info.value.msg_type == "agent_state"


def test_rejects_bad_values() -> None:
    reject(mutate(agent_state(), src="uav/1"), "value")
    reject(mutate(agent_state(), mission="*"), "value")
    reject(mutate(agent_state(), seq=2**64 - 1), "value")
    reject(mutate(agent_state(), seq=-5), "value")
    reject(mutate(agent_state(), time=math.nan), "value")
    reject(mutate(agent_state(), vx_mps=-math.inf), "value")
    reject(mutate(agent_state(), battery=2.0), "value")
    reject(mutate(agent_state(), link="radio"), "value")
    reject(mutate(measurement(), error_bound=[0.1, -0.1]), "value")
    reject(mutate(measurement(), velocity=[0.1]), "value")
    reject(mutate(announce(), n_chunks=4), "value")
    reject(mutate(chunk(), data=b"other bytes"), "value")
    reject(mutate(est_chunk(), data=b"other bytes"), "value")
    reject(encode(est_chunk()), "type", DatabaseChunk)  # same fields, another type
    cov = array_wire("<f8", [K, K], np.array([[1.0, 2.0], [0.0, 1.0]]).tobytes())
    reject(mutate(estimate(), cov=cov), "value")
    huge = np.array([[1e308, 1e308], [-1e308, 1e308]])  # |a - b| overflows
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reject(mutate(estimate(), cov=array_wire("<f8", [K, K], huge.tobytes())), "value")
    depth = np.full((T, NY, NX), np.nan, np.float32)
    reject(mutate(estimate(), depth=array_wire("<f4", [T, NY, NX], depth.tobytes())), "value")
    # ints are accepted for floats (another encoder may write 0 for 0.0)
    assert decode(mutate(agent_state(), x_m=3)) == agent_state(x_m=3.0)


def test_rejects_bad_arrays() -> None:
    e = estimate()
    depth = e.depth.tobytes()
    shape = [T, NY, NX]
    for dtype in (">f4", "<f2", "<c8", "|O", "<U3", "f4", 4, None):
        reject(mutate(e, depth=array_wire(dtype, shape, depth)), "array")  # type: ignore[arg-type]
    reject(mutate(e, depth=array_wire("<f8", shape, e.depth.astype("<f8").tobytes())), "array")
    reject(mutate(e, depth=array_wire("<f4", shape, depth[:-4])), "array")  # truncated
    reject(mutate(e, depth=array_wire("<f4", shape, depth + b"\0" * 4)), "array")
    reject(mutate(e, depth=array_wire("<f4", [T, NY], depth)), "array")  # rank
    reject(mutate(e, depth=array_wire("<f4", [T * NY * NX], depth)), "array")
    reject(mutate(e, depth=array_wire("<f4", [T, NY, -NX], depth)), "array")
    reject(mutate(e, depth=array_wire("<f4", [T, NY, 5.0], depth)), "array")
    reject(mutate(e, depth=array_wire("<f4", [T, NY, True], depth)), "array")
    reject(mutate(e, depth=array_wire("<f4", [1] * 9, depth)), "array")
    reject(mutate(e, depth=array_wire("<f4", "3,4,5", depth)), "array")  # type: ignore[arg-type]
    reject(mutate(e, depth=array_wire("<f4", shape, "text")), "array")  # type: ignore[arg-type]
    reject(mutate(e, depth=[[0.0]]), "array")
    reject(mutate(e, depth={"dtype": "<f4", "shape": shape}), "array")
    reject(mutate(e, depth={**array_wire("<f4", shape, depth), "order": "C"}), "array")
    # a shape that agrees with its data but not with the other arrays
    small = np.zeros((T, NY, NX - 1), np.float32)
    reject(mutate(e, depth=array_wire("<f4", [T, NY, NX - 1], small.tobytes())), "array")
    reject(mutate(e, param_names=["a", "b", "c"]), "array")


def test_rejects_huge_declared_shapes() -> None:
    e = estimate()
    for shape in (
        [2**40, 2**40, 2**40],
        [MAX_ARRAY_ELEMENTS + 1, 1, 1],
        [2**62, 2**62, 0],
        [0, 2**62, 2**62],  # no elements, but numpy could not even make the view
    ):
        payload = mutate(e, depth=array_wire("<f4", shape, b"\0" * 16))
        with pytest.raises(DecodeError) as info:
            decode(payload)
        assert info.value.reason == "too_large" and info.value.field == "depth"
    reject(mutate(e, depth=array_wire("<f4", [2**40, 2**40, 2**40], b"")), "too_large")
    reject(mutate(plan_intent(), cells=array_wire("<i8", [2000, 2], b"\0" * 32000)), "too_large")


def test_decode_never_raises_anything_else_on_unhashable_or_odd_values() -> None:
    odd: list[Any] = [
        None,
        [],
        {},
        [[]],
        {"a": {"b": []}},
        b"\x00" * 10,
        2**64 - 1,
        -(2**63),
        1e308,
    ]
    for tag, cls in MESSAGE_TYPES.items():
        msg = FACTORIES[cls]()
        for name in (f.name for f in dataclasses.fields(msg)):
            for value in odd:
                try:
                    decode(mutate(msg, **{name: value}))
                except DecodeError as e:
                    assert e.reason in DECODE_REASONS and e.reason != "internal", (tag, name, e)


def test_bytes_like_payloads() -> None:
    good = encode(agent_state())
    assert decode(bytearray(good)) == decode(memoryview(good)) == agent_state()
    reject(memoryview(np.zeros(4, np.int32)), "not_msgpack")  # type: ignore[arg-type]


def test_a_decoder_bug_still_raises_decode_error(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def broken(self: Any, value: Any) -> Any:
        raise RuntimeError("bug")

    payload = encode(drop_event())
    monkeypatch.setattr(type(AgentState._RULES["battery"]), "check", broken)  # every float
    with caplog.at_level(logging.ERROR, logger="swarm.messages"):
        reject(payload, "internal")
    assert any(r.exc_info for r in caplog.records)


# ----------------------------------------------------------------------------- fuzzing

GOOD_PAYLOADS = [encode(m) for m in VARIANTS]

wire_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20)
    | st.binary(max_size=64),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.sampled_from(["dtype", "shape", "data", "x"]), inner, max_size=4)
    ),
    max_leaves=12,
)


def assert_decodes_or_rejects(payload: bytes) -> None:
    try:
        msg = decode(payload)
    except DecodeError as e:
        assert e.reason in DECODE_REASONS and e.reason != "internal", str(e)
        assert isinstance(e, SwarmError)
    else:
        assert decode(encode(msg)) == msg


FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.binary(max_size=512))
def test_fuzz_random_bytes(payload: bytes) -> None:
    assert_decodes_or_rejects(payload)


@FUZZ
@given(
    st.sampled_from(GOOD_PAYLOADS),
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=4),
    st.integers(0, 10**6),
)
def test_fuzz_byte_mutations(payload: bytes, flips: list[tuple[int, int]], cut: int) -> None:
    data = bytearray(payload)
    for pos, byte in flips:
        data[pos % len(data)] = byte
    assert_decodes_or_rejects(bytes(data))
    assert_decodes_or_rejects(bytes(data[: cut % (len(data) + 1)]))


@FUZZ
@given(st.sampled_from(VARIANTS), st.data())
def test_fuzz_field_replacements(msg: Message, data: st.DataObject) -> None:
    body = payload_dict(msg)
    name = data.draw(st.sampled_from(sorted(body)))
    value = data.draw(wire_values)
    if isinstance(body[name], dict) and data.draw(st.booleans()):  # an array: mutate a part
        part = data.draw(st.sampled_from(["dtype", "shape", "data"]))
        body[name] = {**body[name], part: value}
    else:
        body[name] = value
    assert_decodes_or_rejects(pack(body))


ARRAY_FIELDS = [
    (m, name)
    for m in (plan_intent(), estimate())
    for name, v in payload_dict(m).items()
    if isinstance(v, dict)
]


@FUZZ
@given(
    st.sampled_from(ARRAY_FIELDS),
    st.sampled_from([*WIRE_DTYPES, ">f4", "<f2", "|V8", "x"]),
    st.lists(
        st.sampled_from([0, 1, 2, 3, 4, 5, 2**31, 2**62, 2**64 - 1, -1]) | st.integers(0, 64),
        max_size=5,
    ),
    st.booleans(),
    st.binary(max_size=64),
)
def test_fuzz_array_headers(
    case: tuple[Message, str], dtype: str, shape: list[int], exact: bool, junk: bytes
) -> None:
    msg, name = case
    body = payload_dict(msg)
    n = math.prod(shape) if all(0 <= d < 64 for d in shape) else 1
    itemsize = WIRE_DTYPES[dtype].itemsize if dtype in WIRE_DTYPES else 4
    data = bytes(n * itemsize) if exact and n * itemsize < 10**6 else junk
    body[name] = array_wire(dtype, shape, data)
    assert_decodes_or_rejects(pack(body))


# ----------------------------------------------------------------------------- DecodeStats


def test_decode_stats_counts_and_logs(caplog: pytest.LogCaptureFixture) -> None:
    stats = DecodeStats()
    key = "swarm/m_1/agent/uav-1/state"
    good = encode(agent_state())
    assert stats.decode(good, AgentState, key=key) == agent_state()
    with caplog.at_level(logging.WARNING, logger="swarm.messages"):
        for _ in range(5):
            assert stats.decode(b"\xc1", AgentState, key=key) is None
        assert stats.decode(encode(drop_event()), AgentState, key=key) is None
        assert stats.decode(good, key="other", max_bytes=10) is None
    assert stats.accepted == 1 and stats.total == 7
    assert stats.count(key=key) == 6
    assert stats.count(reason="not_msgpack") == 5
    assert stats.count(key=key, msg_type="drop_event", reason="type") == 1
    assert stats.count(msg_type="agent_state", reason="not_msgpack") == 5  # the expected type
    assert stats.count(key="other", msg_type="?", reason="too_large") == 1
    snap = stats.snapshot()
    assert snap["accepted"] == 1 and snap["dropped"] == 7
    assert snap["by_reason"] == {"not_msgpack": 5, "type": 1, "too_large": 1}
    assert {"key": key, "type": "agent_state", "reason": "not_msgpack", "count": 5} in snap[
        "entries"
    ]
    # logged at counts 1, 2, 4 of the garbage, once for each other entry
    assert len(caplog.records) == 5
    assert all(r.levelno == logging.WARNING for r in caplog.records)


def test_decode_stats_bounds_its_keys() -> None:
    stats = DecodeStats(max_keys=3)
    for i in range(10):
        stats.decode(b"\xc1", key=f"k{i}")
    assert stats.total == 10
    assert stats.count(key=DecodeStats.OTHER) == 7
    assert len(stats.snapshot()["entries"]) == 4


def test_a_depth_comes_with_its_error_and_a_local_surrogate_with_its_error() -> None:
    with pytest.raises(MessageError, match="come together"):
        measurement(depth_m=0.1)
    with pytest.raises(MessageError, match="come together"):
        estimate(local_jacobian=np.ones((1, NY, NX, 3, K), dtype=np.float32))
    with pytest.raises(MessageError, match="more steps"):
        estimate(
            local_jacobian=np.ones((T + 1, NY, NX, 3, K), dtype=np.float32),
            local_error=np.ones((T + 1, NY, NX, 3), dtype=np.float32),
        )
    with pytest.raises(MessageError):
        measurement(stranded="yes")
