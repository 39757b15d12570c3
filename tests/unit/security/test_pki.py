"""``swarm keys init``: the CA, certificates, keys and roster it writes, and its refusals."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from swarm.bus.config import BusConfig
from swarm.security import KeysError, Roster, init_keys
from swarm.security.signing import load_signer

NODES = {"ground": "ground", "uav1": "agent", "uav2": "agent", "world": "world"}


def test_keys_are_a_ca_and_certificates_signed_by_it(tmp_path: Path) -> None:
    root = tmp_path / "k"
    init_keys(root, "m1", NODES, days=3, hosts=["ground.local", "10.0.0.7"])
    ca = x509.load_pem_x509_certificate((root / "ca.pem").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for node, role in NODES.items():
        cert = x509.load_pem_x509_certificate((root / node / "tls.pem").read_bytes())
        assert cert.issuer == ca.subject
        pub = ca.public_key()
        assert isinstance(pub, ec.EllipticCurvePublicKey)
        cert.verify_directly_issued_by(ca)
        cn = cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value
        ou = cert.subject.get_attributes_for_oid(x509.NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value
        assert (cn, ou) == (node, role)
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert {node, "localhost", "ground.local"} <= set(san.get_values_for_type(x509.DNSName))
        assert (cert.not_valid_after_utc - cert.not_valid_before_utc).days == 3
        for secret in ("tls.key", "sign.key"):
            assert stat.S_IMODE((root / node / secret).stat().st_mode) == 0o600
        # the node's bus settings load (paths relative to the file) and its key is the roster's
        cfg = BusConfig.from_file(root / node / "bus.json5")
        assert cfg.secure and Path(cfg.tls["cert"]) == (root / node / "tls.pem").resolve()  # type: ignore[index]
        signer = load_signer(node, root / node / "sign.key")
        sealed = signer.seal(f"swarm/m1/agent/{node}/state", b"x")
        assert sealed.startswith(b"FSG1")
    roster = Roster.load(root / "roster.json")
    assert roster.mission == "m1" and {n: r for n, (r, _) in roster.nodes.items()} == NODES
    assert stat.S_IMODE((root / "ca.key").stat().st_mode) == 0o600


@pytest.mark.parametrize(
    ("mission", "nodes", "match"),
    [
        ("m 1", NODES, "mission 'm 1' is not an id"),
        ("m1", {"ground": "ground", "uav/1": "agent"}, "node 'uav/1' is not an id"),
        ("m1", {"ground": "ground", "uav1": "pilot"}, "role 'pilot'"),
        ("m1", {"uav1": "agent"}, "exactly one ground station, got 0"),
        ("m1", {"g1": "ground", "g2": "ground"}, "exactly one ground station, got 2"),
        ("m1", {}, "no nodes"),
    ],
)
def test_bad_rosters_are_refused(
    tmp_path: Path, mission: str, nodes: dict[str, str], match: str
) -> None:
    with pytest.raises(KeysError, match=match):
        init_keys(tmp_path / "k", mission, nodes)
    assert not (tmp_path / "k" / "ca.pem").exists()


def test_existing_keys_are_never_overwritten(tmp_path: Path) -> None:
    init_keys(tmp_path / "k", "m1", NODES)
    before = (tmp_path / "k" / "ca.pem").read_bytes()
    with pytest.raises(KeysError, match="holds mission keys already"):
        init_keys(tmp_path / "k", "m1", NODES)
    assert (tmp_path / "k" / "ca.pem").read_bytes() == before


def test_the_command_prints_json_and_one_line_errors(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "swarm.cli", "keys", "init", "--mission", "m1", "--out",
           str(tmp_path / "k"), "--agents", "a1,a2", "--json"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out["nodes"]) == {"ground", "a1", "a2", "world"}
    assert Path(out["nodes"]["a1"]["bus_config"]).is_file()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1
    dup = subprocess.run([*cmd[:-3], "--agents", "a1,a1"], capture_output=True, text=True)
    assert dup.returncode == 2 and "given twice" in dup.stderr


def test_a_bad_roster_file_is_named(tmp_path: Path) -> None:
    init_keys(tmp_path / "k", "m1", NODES)
    p = tmp_path / "k" / "roster.json"
    data = json.loads(p.read_text())
    data["nodes"]["uav1"]["ed25519"] = "00" * 31
    p.write_text(json.dumps(data))
    with pytest.raises(KeysError, match="uav1: not an Ed25519 public key"):
        Roster.load(p)
    p.write_text("{")
    with pytest.raises(KeysError, match="cannot read"):
        Roster.load(p)
