"""The swarm bus: Zenoh configuration, key space, codec, reliable channels.

- :mod:`swarm.bus.keys`: every key expression of the swarm (builders, selectors,
  :func:`~swarm.bus.keys.parse_key`) and the message type each key carries.
- :mod:`swarm.messages` (the codec): the versioned MessagePack wire schema,
  :func:`~swarm.messages.encode`, :func:`~swarm.messages.decode` and
  :class:`~swarm.messages.DecodeStats` (bad payloads counted and dropped).

Still to come: the Zenoh config helper (every node a router), the transport
interface with its in-memory stand-in, reliable channels (advanced
publisher/subscriber, de-duplication by source and sequence number), chunked
database transfer, relay and link monitoring.

Errors: :class:`~swarm.bus.keys.KeyExprError` (an :class:`~swarm.errors.InputError`)
for ids and keys outside the key space.
"""

from swarm.bus.keys import (
    PREFIX,
    ROLES,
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
    database_key,
    drop_key,
    estimate_key,
    measurement_key,
    message_type,
    mission_selector,
    parse_key,
    plan_key,
    state_key,
)

__all__ = [
    "PREFIX",
    "ROLES",
    "Key",
    "KeyExprError",
    "Topic",
    "ack_key",
    "agent_key",
    "agents_selector",
    "alive_key",
    "alive_selector",
    "chunk_key",
    "chunks_selector",
    "database_key",
    "drop_key",
    "estimate_key",
    "measurement_key",
    "message_type",
    "mission_selector",
    "parse_key",
    "plan_key",
    "state_key",
]
