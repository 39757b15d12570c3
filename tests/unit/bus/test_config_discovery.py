"""The discovery part of :class:`swarm.bus.config.BusConfig` (``autoconnect``)."""

from __future__ import annotations

import json
from typing import Any

import pytest
import zenoh

from swarm.bus.config import BusConfig, BusConfigError


def _get(conf: zenoh.Config, path: str) -> Any:
    return json.loads(conf.get_json(path))


def test_autoconnect_turns_on_router_autoconnect_over_gossip() -> None:
    on = BusConfig(autoconnect=True).to_zenoh()
    assert _get(on, "scouting/gossip/enabled") is True
    assert _get(on, "scouting/gossip/autoconnect")["router"] == ["router"]
    assert _get(on, "scouting/gossip/autoconnect_strategy")["router"]["to_router"] == "always"
    assert _get(on, "scouting/multicast/enabled") is False  # still no multicast
    off = BusConfig().to_zenoh()  # Zenoh's defaults: a router connects to nothing it hears of
    assert _get(off, "scouting/gossip/autoconnect") is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"autoconnect": "yes"}, "autoconnect: expected true or false"),
        ({"extra": {"scouting/gossip/autoconnect": ["router"]}}, "set by BusConfig itself"),
    ],
)
def test_bad_discovery_settings_are_named(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(BusConfigError, match=match):
        BusConfig(**kwargs)


def test_autoconnect_from_a_settings_file(tmp_path: Any) -> None:
    f = tmp_path / "bus.json5"
    f.write_text("{autoconnect: true}")
    assert BusConfig.from_file(f).autoconnect is True
