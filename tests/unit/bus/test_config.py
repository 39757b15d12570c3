"""Tests of the Zenoh configuration (:mod:`swarm.bus.config`)."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from swarm.bus.config import (
    DEFAULT_MAX_MESSAGE_BYTES,
    BusConfig,
    BusConfigError,
    open_session,
    parse_endpoint,
    zenoh_id,
)
from swarm.errors import InputError


def _get(conf: zenoh.Config, path: str) -> Any:
    return json.loads(conf.get_json(path))


@pytest.fixture
def busy_port() -> Iterator[int]:
    """A loopback TCP port held open by a listening socket."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


def test_defaults_build_a_router_with_nothing_implicit() -> None:
    conf = BusConfig().to_zenoh()
    assert _get(conf, "mode") == "router"
    # no listen endpoint given: none opened (not Zenoh's default tcp/[::]:7447)
    assert _get(conf, "listen/endpoints") == []
    assert _get(conf, "connect/endpoints") == []
    assert _get(conf, "scouting/multicast/enabled") is False
    assert _get(conf, "transport/link/tx/lease") == 1000
    assert _get(conf, "transport/link/tx/keep_alive") == 4
    assert _get(conf, "transport/shared_memory/enabled") is False
    assert _get(conf, "scouting/delay") == 0


def test_fields_reach_the_zenoh_config() -> None:
    cfg = BusConfig(
        listen=["tcp/127.0.0.1:0", "udp/[::1]:7448"],
        connect=("tcp/10.0.0.2:7447",),
        lease_ms=2500,
        keep_alive=5,
        multicast_scouting=True,
        shared_memory=True,
        extra={"transport/link/rx/max_message_size": 1 << 24},
    )
    conf = cfg.to_zenoh(zid=zenoh_id("m", "uav1"))
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0", "udp/[::1]:7448"]
    assert _get(conf, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert _get(conf, "transport/link/tx/lease") == 2500
    assert _get(conf, "transport/link/tx/keep_alive") == 5
    assert _get(conf, "scouting/multicast/enabled") is True
    assert _get(conf, "transport/shared_memory/enabled") is True
    assert _get(conf, "transport/link/rx/max_message_size") == 1 << 24
    assert _get(conf, "id") == zenoh_id("m", "uav1")
    assert cfg.max_message_bytes == 1 << 24
    assert BusConfig().max_message_bytes == DEFAULT_MAX_MESSAGE_BYTES
    # lists are frozen into tuples; the config is hashable and comparable
    assert cfg.listen == ("tcp/127.0.0.1:0", "udp/[::1]:7448")
    assert hash(cfg) == hash(BusConfig(**{f: getattr(cfg, f) for f in cfg.__dataclass_fields__}))


@pytest.mark.parametrize(
    "endpoint",
    [
        "tcp/127.0.0.1:7447",
        "udp/192.168.1.10:7447",
        "tls/ground.local:7447",
        "quic/ground.local:7447",
        "tcp/[::1]:7447",
        "tcp/[fe80::1%eth0]:7447",
        "udp/host-1:7447#iface=eth0",
        "tcp/localhost:7447?prio=1-7",
    ],
)
def test_good_endpoints(endpoint: str) -> None:
    assert parse_endpoint(endpoint) == endpoint


@pytest.mark.parametrize(
    ("endpoint", "why"),
    [
        ("127.0.0.1:7447", "expected <protocol>/<host>:<port>"),
        ("tcp/127.0.0.1", "expected <protocol>/<host>:<port>"),
        ("tcp/:7447", "expected <protocol>/<host>:<port>"),
        ("tcp/a b:7447", "expected <protocol>/<host>:<port>"),
        ("http/127.0.0.1:7447", "protocol 'http' is not one of tcp, udp, tls, quic"),
        ("tcp/127.0.0.1:70000", "port 70000"),
        ("tcp/127.0.0.1:0", "port 0 is not in 1 to 65535"),
        (7447, "expected a string"),
    ],
)
def test_bad_endpoints_are_named(endpoint: Any, why: str) -> None:
    with pytest.raises(BusConfigError) as info:
        parse_endpoint(endpoint, what="connect endpoint")
    assert why in str(info.value)
    assert repr(endpoint) in str(info.value)
    assert str(info.value).startswith("connect endpoint")


def test_listen_port_zero_is_allowed_but_not_for_connect() -> None:
    assert BusConfig(listen=["tcp/127.0.0.1:0"]).listen == ("tcp/127.0.0.1:0",)
    with pytest.raises(BusConfigError, match=r"connect endpoint 'tcp/127.0.0.1:0'"):
        BusConfig(connect=["tcp/127.0.0.1:0"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "peer"}, r"mode: 'peer' is not supported"),
        ({"lease_ms": 0}, r"lease_ms: expected an integer >= 1"),
        ({"lease_ms": 1000.0}, r"lease_ms: expected an integer"),
        ({"keep_alive": True}, r"keep_alive: expected an integer"),
        ({"lease_ms": 3, "keep_alive": 4}, r"lease_ms: 3 ms is shorter"),
        ({"shared_memory": "no"}, r"shared_memory: expected true or false"),
        ({"listen": "tcp/127.0.0.1:7447"}, r"listen: expected a list of endpoints"),
        ({"extra": {"mode": "peer"}}, r"extra: 'mode' is set by BusConfig itself"),
        ({"extra": {"/a/b": 1}}, r"extra: '/a/b' is not a Zenoh config path"),
        ({"extra": {"a/b": float("nan")}}, r"extra: 'a/b': not a JSON value"),
    ],
)
def test_bad_settings_are_named(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(BusConfigError, match=match):
        BusConfig(**kwargs)


@pytest.fixture
def tls_files(tmp_path: Path) -> dict[str, str]:
    """A tls section of files that exist (BusConfig checks only that; the real certificates
    of ``swarm keys init`` are opened in tests/integration/test_bus_loopback.py)."""
    out = {}
    for name in ("ca", "cert", "key"):
        (tmp_path / f"{name}.pem").write_text("-", "utf-8")
        out[name] = str(tmp_path / f"{name}.pem")
    return out


def test_quic_endpoints_take_the_tls_material(tls_files: dict[str, str]) -> None:
    cfg = BusConfig(listen=["quic/0.0.0.0:7447"], connect=["tls/10.0.0.1:7447",
                    "quic/10.0.0.2:7447"], tls=tls_files)  # fmt: skip
    conf = cfg.to_zenoh()
    assert _get(conf, "listen/endpoints") == ["quic/0.0.0.0:7447"]
    assert _get(conf, "connect/endpoints") == ["tls/10.0.0.1:7447", "quic/10.0.0.2:7447"]
    # Zenoh's QUIC link reads the tls section (zenoh-link-commons/src/quic): the same keys
    tls = "transport/link/tls"
    assert _get(conf, f"{tls}/root_ca_certificate") == tls_files["ca"]
    assert _get(conf, f"{tls}/listen_certificate") == _get(conf, f"{tls}/connect_certificate")
    assert _get(conf, f"{tls}/enable_mtls") is True


@pytest.mark.parametrize(
    ("kwargs", "setting", "match"),
    [
        ({"listen": ["quic/127.0.0.1:0"]}, "listen",
         r"^endpoint 'quic/127.0.0.1:0': quic/ needs the mission's certificates \(tls: "),
        ({"connect": ["tcp/10.0.0.1:7447", "quic/10.0.0.1:7447"]}, "connect",
         r"^endpoint 'quic/10.0.0.1:7447': quic/ needs"),
    ],
)  # fmt: skip
def test_quic_without_certificates_is_refused(
    kwargs: dict[str, Any], setting: str, match: str
) -> None:
    with pytest.raises(BusConfigError, match=match) as info:
        BusConfig(**kwargs)
    assert info.value.setting == setting


@pytest.mark.parametrize("plain", ["tcp/10.0.0.1:7447", "udp/10.0.0.1:7447"])
def test_with_tls_a_plain_endpoint_is_refused(tls_files: dict[str, str], plain: str) -> None:
    with pytest.raises(BusConfigError) as info:
        BusConfig(connect=["quic/10.0.0.2:7447", plain], tls=tls_files)
    assert str(info.value) == (
        f"endpoint {plain!r}: with tls set every endpoint must be tls/HOST:PORT or quic/HOST:PORT"
    )
    assert info.value.setting == "connect"


def test_zenoh_rejects_an_extra_setting_by_path() -> None:
    cfg = BusConfig(extra={"transport/link/tx/no_such_setting": 1})
    with pytest.raises(BusConfigError, match=r"zenoh setting 'transport/link/tx/no_such_setting'"):
        cfg.to_zenoh()


def test_errors_are_input_errors() -> None:
    assert issubclass(BusConfigError, InputError)


def test_from_args_layers_file_and_command_line(tmp_path: Path) -> None:
    path = tmp_path / "bus.json5"
    path.write_text(
        """// a JSON5 config file
        {
          listen: ['tcp/0.0.0.0:7447'],   /* single quotes, unquoted keys */
          connect: ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447",],
          lease_ms: 1500,
          "extra": {"transport/link/rx/max_message_size": 16777216,},
        }
        """,
        encoding="utf-8",
    )
    from_file = BusConfig.from_args(config_file=path)
    assert from_file.listen == ("tcp/0.0.0.0:7447",)
    assert from_file.connect == ("tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447")
    assert from_file.lease_ms == 1500
    assert from_file.max_message_bytes == 16777216
    # the command line replaces the file's endpoints, the rest stays
    layered = BusConfig.from_args(listen=["tcp/127.0.0.1:7000"], connect=[], config_file=str(path))
    assert layered.listen == ("tcp/127.0.0.1:7000",)
    assert layered.connect == ()
    assert layered.lease_ms == 1500
    # without a file: the defaults
    assert BusConfig.from_args() == BusConfig()
    assert BusConfig.from_args(connect=["tcp/127.0.0.1:7447"]).connect == ("tcp/127.0.0.1:7447",)


def test_plain_json_file(tmp_path: Path) -> None:
    path = tmp_path / "bus.json"
    path.write_text(json.dumps({"connect": ["tls/ground:7447"], "keep_alive": 2}), "utf-8")
    cfg = BusConfig.from_file(path)
    assert cfg.connect == ("tls/ground:7447",) and cfg.keep_alive == 2


def test_unknown_key_in_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "bus.json5"
    path.write_text("{listen: [], lease: 1000}", encoding="utf-8")
    with pytest.raises(BusConfigError) as info:
        BusConfig.from_args(config_file=path)
    text = str(info.value)
    assert "unknown setting 'lease'" in text and str(path) in text


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("{listen: [", "not JSON5: line 1, column 11: Unexpected end of input"),
        ('{\n  lease_ms: 1000,\n  connect: ["a" "b"],\n}', r"not JSON5: line 3, column 17"),
        ("{\n  lease_ms: 1000,\n  lease_ms: 2000,\n}", r"not JSON5: Duplicate key \"lease_ms\""),
        ('{extra: {"a/b": "x\ny"}}', r"not JSON5: line 1, column 19: Unexpected \"\\n\""),
        ("", "not JSON5: Empty strings"),
        ("[1, 2]", "expected a map of settings"),
        ('{connect: ["tcp/x"]}', r"connect endpoint 'tcp/x'"),
        ("{lease_ms: 'soon'}", r"lease_ms: expected an integer"),
    ],
)
def test_bad_files_are_one_line_naming_the_file_and_where(
    tmp_path: Path, content: str, match: str
) -> None:
    path = tmp_path / "bus.json5"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(BusConfigError, match=match) as info:
        BusConfig.from_file(path)
    text = str(info.value)
    assert text.startswith(f"bus config {str(path)!r}: ") and "\n" not in text


def test_layers_merge_key_by_key(tmp_path: Path) -> None:
    """A process's own [bus], then the --bus-config file, then the environment, then flags:
    each replaces only the keys it sets (maps merge by their keys)."""
    path = tmp_path / "bus.json5"
    path.write_text(
        "{lease_ms: 1500, extra: {'transport/link/rx/max_message_size': 16777216}}", "utf-8"
    )
    base = {
        "listen": ["tcp/0.0.0.0:7448"],
        "connect": ["tcp/10.0.0.1:7447"],
        "keep_alive": 3,
        "extra": {"transport/link/tx/batch_size": 8192},
    }
    cfg = BusConfig.from_args(None, None, path, base=base, environ={})
    assert cfg.listen == ("tcp/0.0.0.0:7448",) and cfg.connect == ("tcp/10.0.0.1:7447",)
    assert (cfg.lease_ms, cfg.keep_alive) == (1500, 3)
    assert dict(cfg.extra) == {
        "transport/link/tx/batch_size": 8192,
        "transport/link/rx/max_message_size": 16777216,
    }
    env = {"FLOODSWARM_CONNECT": " tcp/10.0.0.9:7447 , tcp/10.0.0.3:7448 ", "FLOODSWARM_LISTEN": ""}
    cfg = BusConfig.from_args(None, None, path, base=base, environ=env)
    assert cfg.connect == ("tcp/10.0.0.9:7447", "tcp/10.0.0.3:7448")
    assert cfg.listen == ("tcp/0.0.0.0:7448",)  # empty: not set
    cfg = BusConfig.from_args(["tcp/127.0.0.1:0"], ["tcp/127.0.0.1:9"], path, base=base,
                              environ=env)  # fmt: skip
    assert cfg.listen == ("tcp/127.0.0.1:0",) and cfg.connect == ("tcp/127.0.0.1:9",)
    assert cfg.lease_ms == 1500
    # the file from the environment when no flag names one
    cfg = BusConfig.from_args(environ={"FLOODSWARM_BUS_CONFIG": str(path)})
    assert cfg.lease_ms == 1500
    other = tmp_path / "other.json5"
    other.write_text("{lease_ms: 2500}", "utf-8")
    assert (
        BusConfig.from_args(
            None, None, other, environ={"FLOODSWARM_BUS_CONFIG": str(path)}
        ).lease_ms
        == 2500
    )


def test_a_bad_value_is_named_with_its_layer(tmp_path: Path) -> None:
    path = tmp_path / "bus.json5"
    path.write_text("{lease_ms: 1500}", "utf-8")
    base = {"connect": ["tcp/10.0.0.1:7447"]}
    with pytest.raises(BusConfigError) as info:
        BusConfig.from_args(None, None, path, base=base, base_source="[bus] of 'a.toml'",
                            environ={"FLOODSWARM_CONNECT": "tcp/nowhere"})  # fmt: skip
    assert str(info.value).startswith("$FLOODSWARM_CONNECT: connect endpoint 'tcp/nowhere'")
    with pytest.raises(BusConfigError, match=r"^--listen: listen endpoint 'udp/x'"):
        BusConfig.from_args(["udp/x"], None, path, environ={})
    with pytest.raises(BusConfigError, match=r"^\[bus\] of 'a.toml': keep_alive: expected"):
        BusConfig.from_args(base={"keep_alive": 0}, base_source="[bus] of 'a.toml'", environ={})
    with pytest.raises(BusConfigError, match=r"^\[bus\]: unknown setting 'lease'"):
        BusConfig.from_args(base={"lease": 1}, base_source="[bus]", environ={})


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(BusConfigError, match="cannot read"):
        BusConfig.from_args(config_file=tmp_path / "nope.json5")


def test_zenoh_ids_are_valid_stable_and_distinct() -> None:
    ids = {zenoh_id("m", f"uav{i}") for i in range(200)}
    assert len(ids) == 200
    assert zenoh_id("m", "uav1") == zenoh_id("m", "uav1") != zenoh_id("other", "uav1")
    for zid in ids:
        assert 1 <= len(zid) <= 32 and zid[0] != "0" and int(zid, 16) > 0
    conf = zenoh.Config()
    for zid in list(ids)[:20]:
        conf.insert_json5("id", json.dumps(zid))  # Zenoh accepts them
    with pytest.raises(BusConfigError, match="node id"):
        zenoh_id("m", "uav/1")


def test_port_in_use_gives_one_line_naming_the_endpoint(busy_port: int) -> None:
    endpoint = f"tcp/127.0.0.1:{busy_port}"
    cfg = BusConfig(listen=["tcp/127.0.0.1:0", endpoint])
    t0 = time.monotonic()
    with pytest.raises(BusConfigError) as info:
        open_session(cfg)
    assert time.monotonic() - t0 < 5.0  # no hang
    text = str(info.value)
    assert text == f"cannot listen on {endpoint}: address already in use"
    assert "\n" not in text and ".rs" not in text
    assert info.value.__cause__ is None and info.value.__suppress_context__


def test_open_and_close_a_session() -> None:
    session = open_session(BusConfig(listen=["tcp/127.0.0.1:0"]), zid=zenoh_id("m", "g"))
    try:
        assert str(session.zid()) == zenoh_id("m", "g")
    finally:
        session.close()
