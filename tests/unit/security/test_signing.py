"""Signed payloads: seal and open, every refusal by its reason, and fuzzed decoders."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.bus.config import BusConfig, BusConfigError
from swarm.bus.keys import KeyExprError, parse_key
from swarm.bus.node import DecodeStats, decode_on
from swarm.messages import AgentState, DecodeError, DrifterFix, MessageError, decode, encode
from swarm.security import PayloadSecurity, Roster, access_control, init_keys, may_write
from swarm.security.pki import KeysError

NODES = {"ground": "ground", "uav1": "agent", "uav2": "agent", "world": "world", "mon": "monitor"}


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sig") / "k"
    init_keys(root, "m1", NODES)
    return root


def sec(keys: Path, node: str, window_s: float = 120.0) -> PayloadSecurity:
    return PayloadSecurity.from_settings(
        {"key": str(keys / node / "sign.key"), "roster": str(keys / "roster.json"),
         "window_s": window_s},
        mission="m1", node_id=node, role=NODES[node],
    )  # fmt: skip


def state(agent: str = "uav1", src: str | None = None, t: float | None = None) -> AgentState:
    return AgentState(
        src=src or agent, seq=1, time=time.time() if t is None else t, mission="m1",
        agent=agent, x_m=1.0, y_m=2.0, alt_m=3.0, vx_mps=0.0, vy_mps=0.0, battery=0.5,
        mode="transit", link="direct", estimate_version=0, queue_depth=0, plan_step=0,
    )  # fmt: skip


KEY = "swarm/m1/agent/uav1/state"


def receive(
    keys: Path, payload: bytes, key: str = KEY, window_s: float = 120.0
) -> tuple[object, dict[str, int]]:
    stats = DecodeStats()
    msg = decode_on(key, payload, stats, security=sec(keys, "uav2", window_s))
    return msg, stats.snapshot()["by_reason"]


def test_a_sealed_message_opens_end_to_end(keys: Path) -> None:
    payload = sec(keys, "uav1").seal(KEY, encode(state()))
    msg, reasons = receive(keys, payload)
    assert isinstance(msg, AgentState) and msg.agent == "uav1" and reasons == {}


def test_every_refusal_has_its_reason(keys: Path) -> None:
    u1 = sec(keys, "uav1")
    good = u1.seal(KEY, encode(state()))
    cases = {
        "unsigned": encode(state()),
        "bad_signature": good[:-1] + bytes([good[-1] ^ 1]),
        "unauthorized": u1.seal("swarm/m1/agent/uav2/state", encode(state("uav2", src="uav1"))),
        "replayed": u1.seal(KEY, encode(state(t=time.time() - 600))),
    }
    for reason, payload in cases.items():
        key = "swarm/m1/agent/uav2/state" if reason == "unauthorized" else KEY
        msg, reasons = receive(keys, payload, key)
        assert msg is None and reasons == {reason: 1}, reason
    # a message moved to another key no longer verifies
    assert receive(keys, good, "swarm/m1/agent/uav2/state")[1] == {"bad_signature": 1}
    # the src inside must be the signer, even on the signer's own key
    forged_src = u1.seal(KEY, encode(state(src="uav2")))
    assert receive(keys, forged_src)[1] == {"unauthorized": 1}
    # a signer of another mission's roster: unknown
    other = keys.parent / "other"
    init_keys(other, "m1", {"ground": "ground", "intruder": "agent"})
    intr = PayloadSecurity.from_settings(
        {"key": str(other / "intruder" / "sign.key"), "roster": str(other / "roster.json")},
        mission="m1", node_id="intruder", role="agent",
    )  # fmt: skip
    assert receive(keys, intr.seal(KEY, encode(state())))[1] == {"unknown_signer": 1}
    # the same name with another key: the signature fails
    impostor = PayloadSecurity.from_settings(
        {"key": str(other / "ground" / "sign.key"), "roster": str(other / "roster.json")},
        mission="m1", node_id="ground", role="ground",
    )  # fmt: skip
    ack_key = "swarm/m1/ground/ack/uav1"
    from swarm.messages import Ack

    ack = Ack(src="ground", seq=1, time=time.time(), mission="m1", agent="uav1", kind="drop",
              ids=("uav1-d0",))  # fmt: skip
    assert receive(keys, impostor.seal(ack_key, encode(ack)), ack_key)[1] == {"bad_signature": 1}
    assert receive(keys, sec(keys, "ground").seal(ack_key, encode(ack)), ack_key)[1] == {}


def test_who_may_write_what() -> None:
    m = "swarm/m1"
    assert may_write("ground", "ground", f"{m}/ground/estimate")
    assert not may_write("agent", "uav1", f"{m}/ground/estimate")
    assert may_write("agent", "uav1", f"{m}/agent/uav1/measurement")
    assert not may_write("agent", "uav1", f"{m}/agent/uav2/measurement")
    assert not may_write("ground", "ground", f"{m}/agent/uav1/state")
    assert may_write("world", "world", f"{m}/clock") and not may_write(
        "agent", "uav1", f"{m}/clock"
    )
    assert not may_write("monitor", "mon", f"{m}/agent/mon/state")
    assert not may_write("ground", "ground", "not/a/key")
    sha = "ab" * 32
    for key in (f"{m}/ground/estimate/announce", f"{m}/ground/estimate/{sha}/3"):
        assert may_write("ground", "ground", key)
        assert not may_write("agent", "uav1", key) and not may_write("world", "world", key)


def test_only_the_world_answers_drifter_reads(keys: Path) -> None:
    key = "swarm/m1/world/drifter/uav1-s0/90000"
    fix = DrifterFix(src="uav1", seq=1, time=time.time(), mission="m1", drifter_id="uav1-s0",
                     t0_s=80.0, t1_s=90.0, x_m=1.0, y_m=2.0, velocity=(0.1, 0.0),
                     error_bound=(0.05, 0.05))  # fmt: skip
    assert receive(keys, sec(keys, "uav1").seal(key, encode(fix)), key)[1] == {"unauthorized": 1}
    real = DrifterFix(**{**fix.__dict__, "src": "world"})
    assert receive(keys, sec(keys, "world").seal(key, encode(real)), key)[1] == {}


def test_settings_check_the_node_against_the_roster(keys: Path) -> None:
    with pytest.raises(KeysError, match="not in the mission's roster"):
        PayloadSecurity.from_settings(
            {"key": str(keys / "uav1" / "sign.key"), "roster": str(keys / "roster.json")},
            mission="m1", node_id="uav9", role="agent",
        )  # fmt: skip
    with pytest.raises(KeysError, match="mission 'm1', not 'm2'"):
        PayloadSecurity.from_settings(
            {"key": str(keys / "uav1" / "sign.key"), "roster": str(keys / "roster.json")},
            mission="m2", node_id="uav1", role="agent",
        )  # fmt: skip
    with pytest.raises(BusConfigError, match="window_s"):
        BusConfig(signing={"key": str(keys / "uav1" / "sign.key"),
                           "roster": str(keys / "roster.json"), "window_s": -1})  # fmt: skip
    with pytest.raises(BusConfigError, match="unknown extra"):
        BusConfig(tls={"ca": "a", "cert": "b", "key": "c", "extra": "d"})


def test_access_control_covers_each_role(keys: Path) -> None:
    roster = Roster.load(keys / "roster.json")
    acl = access_control(roster, "m1", "ground")
    assert acl is not None and acl["default_permission"] == "allow"
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {"agents": ["uav1", "uav2"], "worlds": ["world"], "monitors": ["mon"]}
    assert access_control(roster, "m1", "agent") is None


# ----------------------------------------------------------------------------- fuzzing

FUZZ = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@FUZZ
@given(st.binary(max_size=2048))
def test_fuzz_decode_never_crashes(data: bytes) -> None:
    try:
        decode(data)
    except DecodeError as e:
        assert e.reason != "internal"


@FUZZ
@given(
    st.binary(max_size=512), st.sampled_from([KEY, "swarm/m1/ground/estimate", "swarm/m1/clock"])
)
def test_fuzz_envelopes_never_crash_the_receiver(keys: Path, data: bytes, key: str) -> None:
    stats = DecodeStats()
    for payload in (data, b"FSG1" + data, b"FSG1\x04uav1" + data):
        assert decode_on(key, payload, stats, security=sec(keys, "uav2")) is None


@FUZZ
@given(st.integers(0, 400), st.integers(0, 255))
def test_fuzz_a_flipped_byte_of_a_sealed_message_is_refused(keys: Path, pos: int, bit: int) -> None:
    good = sec(keys, "uav1").seal(KEY, encode(state()))
    pos = pos % len(good)
    bad = bytearray(good)
    bad[pos] ^= 1 << (bit % 8)
    msg, reasons = receive(keys, bytes(bad))
    assert msg is None and sum(reasons.values()) == 1


@FUZZ
@given(st.text(max_size=120))
def test_fuzz_keys_parse_or_refuse(text: str) -> None:
    try:
        k = parse_key(text)
    except KeyExprError:
        return
    assert str(k) == text


@FUZZ
@given(st.dictionaries(st.sampled_from(["listen", "connect", "lease_ms", "tls", "signing",
                                        "mode", "extra", "bogus"]),
                       st.one_of(st.none(), st.integers(), st.text(max_size=20),
                                 st.lists(st.text(max_size=20), max_size=3),
                                 st.dictionaries(st.text(max_size=8), st.text(max_size=8), max_size=3)),
                       max_size=4))  # fmt: skip
def test_fuzz_bus_settings_load_or_say_why(data: dict[str, object]) -> None:
    try:
        BusConfig.from_mapping(data)
    except BusConfigError as e:
        assert str(e)


def test_fuzz_roster_files_load_or_say_why(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    p = tmp_path / "roster.json"
    samples = ['{"version": 1}', '{"version": 1, "mission": "m", "nodes": []}',
               '{"version": 1, "mission": "m", "nodes": {"a": {"role": "agent"}}}',
               '{"version": 1, "mission": "m", "nodes": {"a": 5}}', "[]", "null", "\xff"]  # fmt: skip
    samples += [
        bytes(rng.integers(0, 256, 64, dtype=np.uint8)).decode("latin-1") for _ in range(20)
    ]
    for text in samples:
        p.write_text(text, encoding="latin-1")
        with pytest.raises(KeysError):
            Roster.load(p)


def test_messages_with_bad_fields_are_message_errors() -> None:
    with pytest.raises(MessageError):
        state(agent="uav/1")
