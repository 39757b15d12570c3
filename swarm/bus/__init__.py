"""The swarm bus: Zenoh configuration, key space, codec, reliable channels.

- :mod:`swarm.bus.keys`: every key expression of the swarm (builders, selectors,
  :func:`~swarm.bus.keys.parse_key`) and the message type each key carries.
- :mod:`swarm.messages` (the codec): the versioned MessagePack wire schema,
  :func:`~swarm.messages.encode`, :func:`~swarm.messages.decode` and
  :class:`~swarm.messages.DecodeStats` (bad payloads counted and dropped).

- :mod:`swarm.bus.config`: the Zenoh configuration in one place (every node a
  router, explicit endpoints, lease 1 s, shared memory off).
- :mod:`swarm.bus.node`: :class:`~swarm.bus.node.BusNode` (one Zenoh session:
  best-effort state, reliable events and estimates, de-duplication, queryable
  database chunks, liveliness); it re-exports the names of the modules below.
- :mod:`swarm.bus.transport`: the :class:`~swarm.bus.transport.Transport`
  protocol processes depend on, counters, sequence numbers, outgoing checks.
- :mod:`swarm.bus.receive`: the receiving path of a subscription.
- :mod:`swarm.bus.links`: :class:`~swarm.bus.links.LinkMonitor` (direct,
  relayed or lost per peer).
- :mod:`swarm.bus.transfer`: large files (the PCE database, packed estimates) in
  chunks over queries, fetched with resume.
- :mod:`swarm.bus.estimates`: the receiving side of chunked estimates (resume, supersede).
- :mod:`swarm.bus.memory`: the in-memory transport of unit tests.

Only the key space is re-exported here, so that importing it does not load
Zenoh.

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
    clock_key,
    command_key,
    database_key,
    drifter_key,
    drifters_selector,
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
    "clock_key",
    "command_key",
    "database_key",
    "drifter_key",
    "drifters_selector",
    "drop_key",
    "estimate_announce_key",
    "estimate_chunk_key",
    "estimate_chunks_selector",
    "estimate_key",
    "measurement_key",
    "message_type",
    "mission_selector",
    "parse_key",
    "plan_key",
    "state_key",
]
