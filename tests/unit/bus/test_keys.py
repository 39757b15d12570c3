"""Tests of the key space (:mod:`swarm.bus.keys`): builders, parser, carried types."""

from __future__ import annotations

import hashlib
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.bus import (
    Key,
    KeyExprError,
    Topic,
    ack_key,
    agent_key,
    agents_selector,
    alive_key,
    alive_selector,
    chunk_key,
    chunks_selector,
    clock_key,
    command_key,
    database_key,
    drifter_key,
    drop_key,
    estimate_announce_key,
    estimate_chunk_key,
    estimate_chunks_selector,
    estimate_key,
    measurement_key,
    message_type,
    mission_selector,
    parse_key,
    plan_key,
    state_key,
)
from swarm.errors import InputError
from swarm.messages import (
    MESSAGE_TYPES,
    Ack,
    AgentState,
    DatabaseAnnounce,
    DatabaseChunk,
    DrifterFix,
    DropEvent,
    EstimateAnnounce,
    EstimateChunk,
    FloodEstimate,
    Measurement,
    MissionClock,
    OperatorCommand,
    PlanIntent,
)

SHA = hashlib.sha256(b"db").hexdigest()

# (built key, expected string, topic, parts, carried type)
CASES: list[tuple[str, str, Topic, dict[str, Any], type | None]] = [
    (estimate_key("m1"), "swarm/m1/ground/estimate", Topic.ESTIMATE, {}, FloodEstimate),
    (
        estimate_announce_key("m1"),
        "swarm/m1/ground/estimate/announce",
        Topic.ESTIMATE_ANNOUNCE,
        {},
        EstimateAnnounce,
    ),
    (
        estimate_chunk_key("m1", SHA, 0),
        f"swarm/m1/ground/estimate/{SHA}/0",
        Topic.ESTIMATE_CHUNK,
        {"sha256": SHA, "index": 0},
        EstimateChunk,
    ),
    (database_key("m1"), "swarm/m1/ground/pce", Topic.DATABASE, {}, DatabaseAnnounce),
    (
        chunk_key("m1", SHA, 12),
        f"swarm/m1/ground/pce/{SHA}/12",
        Topic.CHUNK,
        {"sha256": SHA, "index": 12},
        DatabaseChunk,
    ),
    (ack_key("m1", "uav-2"), "swarm/m1/ground/ack/uav-2", Topic.ACK, {"node": "uav-2"}, Ack),
    (
        state_key("m1", "uav_1"),
        "swarm/m1/agent/uav_1/state",
        Topic.STATE,
        {"node": "uav_1"},
        AgentState,
    ),
    (plan_key("m1", "a"), "swarm/m1/agent/a/plan", Topic.PLAN, {"node": "a"}, PlanIntent),
    (drop_key("m1", "a"), "swarm/m1/agent/a/drop", Topic.DROP, {"node": "a"}, DropEvent),
    (
        measurement_key("m1", "a"),
        "swarm/m1/agent/a/measurement",
        Topic.MEASUREMENT,
        {"node": "a"},
        Measurement,
    ),
    (
        alive_key("m1", "agent", "uav-1", "1f3a9c"),
        "swarm/m1/alive/agent/uav-1/1f3a9c",
        Topic.ALIVE,
        {"role": "agent", "node": "uav-1", "zid": "1f3a9c"},
        None,
    ),
    (clock_key("m1"), "swarm/m1/clock", Topic.CLOCK, {}, MissionClock),
    (command_key("m1"), "swarm/m1/ground/command", Topic.COMMAND, {}, OperatorCommand),
    (
        drifter_key("m1", "uav1-s0", 90000),
        "swarm/m1/world/drifter/uav1-s0/90000",
        Topic.DRIFTER,
        {"node": "uav1-s0", "index": 90000},
        DrifterFix,
    ),
    (
        alive_key("m1", "ground", "gs"),
        "swarm/m1/alive/ground/gs",
        Topic.ALIVE,
        {"role": "ground", "node": "gs"},
        None,
    ),
]


@pytest.mark.parametrize(
    ("built", "text", "topic", "parts", "carried"), CASES, ids=lambda c: str(c)
)
def test_build_and_parse(
    built: str, text: str, topic: Topic, parts: dict[str, Any], carried: type | None
) -> None:
    assert built == text
    key = parse_key(text)
    assert key == Key("m1", topic, **parts)
    assert str(key) == text
    assert key.message_type is carried and message_type(topic) is carried


def test_every_message_type_has_a_key() -> None:
    carried = {message_type(t) for t in Topic} - {None}
    assert carried == set(MESSAGE_TYPES.values())
    assert {c[2] for c in CASES} == set(Topic)


def test_agent_key_takes_a_topic_or_its_name() -> None:
    assert agent_key("m", "a", Topic.DROP) == agent_key("m", "a", "drop") == drop_key("m", "a")
    for bad in ("estimate", "ack", Topic.ALIVE, Topic.ESTIMATE, "State"):
        with pytest.raises(KeyExprError):
            agent_key("m", "a", bad)


def test_selectors() -> None:
    assert agents_selector("m", Topic.STATE) == "swarm/m/agent/*/state"
    assert agents_selector("m", "measurement") == "swarm/m/agent/*/measurement"
    assert alive_selector("m") == "swarm/m/alive/**"
    assert alive_selector("m", "agent") == "swarm/m/alive/agent/**"
    assert chunks_selector("m", SHA) == f"swarm/m/ground/pce/{SHA}/*"
    assert estimate_chunks_selector("m", SHA) == f"swarm/m/ground/estimate/{SHA}/*"
    assert estimate_chunks_selector("m") == "swarm/m/ground/estimate/*/*"
    with pytest.raises(KeyExprError):
        estimate_chunks_selector("m", "announce")
    assert mission_selector("m") == "swarm/m/**"
    with pytest.raises(KeyExprError):
        alive_selector("m", "*")


BAD_IDS: list[Any] = [
    "",
    "a/b",
    "a*",
    "**",
    "$*",
    "a#b",
    "a?b",
    "a b",
    "é",
    "x" * 65,
    "a.b",
    None,
    3,
]


@pytest.mark.parametrize("bad", BAD_IDS, ids=repr)
def test_builders_reject_bad_ids(bad: Any) -> None:
    for build in (
        lambda: estimate_key(bad),
        lambda: state_key("m", bad),
        lambda: state_key(bad, "a"),
        lambda: ack_key("m", bad),
        lambda: alive_key("m", bad, "n"),
        lambda: alive_key("m", "agent", bad),
        lambda: agents_selector(bad, "state"),
    ):
        with pytest.raises(KeyExprError) as info:
            build()
        assert isinstance(info.value, InputError)


@pytest.mark.parametrize(
    ("sha", "index"),
    [(SHA.upper(), 0), (SHA[:-1], 0), ("*", 0), (SHA, -1), (SHA, 2**63), (SHA, True), (SHA, "1")],
)
def test_chunk_key_rejects_bad_parts(sha: Any, index: Any) -> None:
    with pytest.raises(KeyExprError):
        chunk_key("m", sha, index)


@pytest.mark.parametrize(
    "key",
    [
        "",
        "swarm",
        "swarm/m1",
        "swarm/m1/",
        "/swarm/m1/ground/estimate",
        "swarm/m1/ground/estimate/",
        "swarm//ground/estimate",
        "Swarm/m1/ground/estimate",
        "other/m1/ground/estimate",
        "swarm/m*/ground/estimate",
        "swarm/**/ground/estimate",
        "swarm/m1/ground/estimates",
        "swarm/m1/ground",
        "swarm/m1/ground/ack",
        "swarm/m1/ground/ack/a/b",
        "swarm/m1/ground/ack/*",
        "swarm/m1/ground/pce/*",
        f"swarm/m1/ground/pce/{SHA}",
        f"swarm/m1/ground/pce/{SHA}/*",
        f"swarm/m1/ground/pce/{SHA}/01",
        f"swarm/m1/ground/pce/{SHA}/-1",
        f"swarm/m1/ground/pce/{SHA}/1.0",
        f"swarm/m1/ground/pce/{SHA}/99999999999999999999",
        f"swarm/m1/ground/pce/{SHA.upper()}/1",
        "swarm/m1/ground/pce/abc/1",
        "swarm/m1/agent/a",
        "swarm/m1/agent/a/status",
        "swarm/m1/agent/*/state",
        "swarm/m1/agent/$*/state",
        "swarm/m1/agent/a/state/x",
        "swarm/m1/agent//state",
        "swarm/m1/alive/agent",
        "swarm/m1/alive/agent/a/b/c",
        "swarm/m1/alive/agent/a/0ab",
        "swarm/m1/alive/agent/a/XYZ",
        "swarm/m1/alive/**",
        "swarm/m1/alive/agent/a?b",
        "swarm/m1/world/truth",
    ],
)
def test_parse_rejects(key: str) -> None:
    with pytest.raises(KeyExprError):
        parse_key(key)


def test_parse_rejects_non_strings() -> None:
    with pytest.raises(KeyExprError):
        parse_key(b"swarm/m1/ground/estimate")  # type: ignore[arg-type]


def test_key_checks_its_parts() -> None:
    for bad in (
        lambda: Key("m", Topic.STATE),  # no agent
        lambda: Key("m", Topic.STATE, node="a", role="agent"),  # a part it does not use
        lambda: Key("m", Topic.CHUNK, sha256=SHA),  # no index
        lambda: Key("m", Topic.ESTIMATE, index=0),
        lambda: Key("m/x", Topic.ESTIMATE),
        lambda: Key("m", Topic.ALIVE, role="agent", node="*"),
    ):
        with pytest.raises(KeyExprError):
            bad()


ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)


@settings(max_examples=200, deadline=None)
@given(
    ids,
    ids,
    ids,
    st.sampled_from(list(Topic)),
    st.text(alphabet="0123456789abcdef", min_size=64, max_size=64),
    st.integers(0, 2**63 - 1),
)
def test_round_trip_of_any_ids(
    mission: str, node: str, role: str, topic: Topic, sha: str, index: int
) -> None:
    by_topic: dict[Topic, dict[str, Any]] = {
        Topic.ESTIMATE: {},
        Topic.DATABASE: {},
        Topic.CHUNK: {"sha256": sha, "index": index},
        Topic.ESTIMATE_ANNOUNCE: {},
        Topic.ESTIMATE_CHUNK: {"sha256": sha, "index": index},
        Topic.ALIVE: {"role": role, "node": node},
        Topic.CLOCK: {},
        Topic.COMMAND: {},
        Topic.DRIFTER: {"node": node, "index": index},
    }
    parts = by_topic.get(topic, {"node": node})
    key = Key(mission, topic, **parts)
    assert parse_key(str(key)) == key
    text = str(key)
    assert not set(text) & set("*$#? ") and "//" not in text and not text.endswith("/")
