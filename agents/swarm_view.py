"""What one agent knows of the swarm: its peers, their drops, the estimates, the operator.

:class:`SwarmView` is plain state fed by the agent's loop (never by a bus
thread) and asked by the planner: each peer's last
:class:`~swarm.messages.AgentState` and when it was heard, where each peer
started (in metres: a state can come before the database whose grid turns
metres into cells), the drop cells heard per agent and step, the cells the
team's plans moved a UAV to without a drop (no water in its reach), the latest flood
estimates, every operator command heard, and the largest clock difference
seen per source. Times are the agent's clock (unix s), passed in: the view
reads no clock of its own.
"""

from __future__ import annotations

from typing import Any

from agents.modes import Command, Link, Mode
from swarm.messages import AgentState, FloodEstimate, OperatorCommand
from swarm.pce.database import GridInfo

__all__ = ["SwarmView"]

Cell = tuple[int, int]


#: a peer in these modes drops no more drifters: it is planned without
LEFT_MODES = (Mode.RTL.value, Mode.LANDED.value)


class SwarmView:
    """The swarm as agent ``me`` heard it (module docstring).

    Parameters
    ----------
    me : str
        This agent's id.
    keep_estimates : int
        How many of the newest estimates to keep (:meth:`estimate_before`).
    """

    def __init__(self, me: str, *, keep_estimates: int = 8) -> None:
        self.me = me
        self._keep = keep_estimates
        #: peer id -> (its last state, when it was heard)
        self.peers: dict[str, tuple[AgentState, float]] = {}
        #: peer id -> (x, y) m where it was before its first drop
        self.origins: dict[str, tuple[float, float]] = {}
        #: agent id -> {database step: drop cell}
        self.drops: dict[str, dict[int, Cell]] = {}
        self.moves: dict[str, dict[int, Cell]] = {}  # agent -> database step -> cell, no drop
        #: the newest estimate, and the latest few by version
        self.estimate: FloodEstimate | None = None
        self.estimates: list[FloodEstimate] = []
        #: every command heard, by id: (action, agents) in the order received
        self.commands: dict[str, tuple[str, tuple[str, ...]]] = {}
        #: largest |local clock - sender's stamp| seen per source, s (a lower bound of the
        #: skew plus the delivery delay)
        self.skew: dict[str, float] = {}

    # ------------------------------------------------------------------ what is heard
    def hear_estimate(self, msg: FloodEstimate) -> None:
        """Keep ``msg`` (the newest, and among the latest few by version)."""
        if self.estimate is None or msg.version > self.estimate.version:
            self.estimate = msg
        if all(e.version != msg.version for e in self.estimates):
            self.estimates = sorted([*self.estimates, msg], key=lambda e: e.version)[-self._keep :]

    def hear_state(self, msg: AgentState, at: float) -> None:
        """A peer's state heard at ``at``; an idle peer's position is its origin."""
        if msg.agent == self.me:
            return
        self.peers[msg.agent] = (msg, at)
        if msg.mode == "idle":
            self.origins[msg.agent] = (float(msg.x_m), float(msg.y_m))

    def hear_drop(self, agent: str, step: int, cell: Cell) -> None:
        """``agent`` dropped in ``cell`` at database step ``step``."""
        self.drops.setdefault(agent, {})[int(step)] = (int(cell[0]), int(cell[1]))

    def note_moves(self, team: list[str], step: int, able: Any, moves: Any) -> None:
        """The team's plan for database step ``step`` moved every member not ``able`` to its
        ``moves`` row without a drop: it is planned from there next (every agent that made
        the same plan notes the same moves, so the next plans agree)."""
        for a, ok, cell in zip(team, able, moves, strict=True):
            if not ok:
                self.moves.setdefault(a, {})[int(step)] = (int(cell[0]), int(cell[1]))

    def hear_command(self, msg: OperatorCommand) -> bool:
        """Note whom ``msg`` holds or recalls; whether it is new and meant for this agent."""
        if msg.command_id in self.commands:
            return False
        self.commands[msg.command_id] = (msg.action, tuple(msg.agents))
        return not msg.agents or self.me in msg.agents

    def note_clock(self, src: str, difference_s: float, limit_s: float) -> bool:
        """Keep the largest clock difference seen from ``src``; whether it is the first over
        ``limit_s`` from that source (to be said once)."""
        first = difference_s > limit_s and self.skew.get(src, 0.0) <= limit_s
        if difference_s > self.skew.get(src, 0.0):
            self.skew[src] = difference_s
        return first

    # ------------------------------------------------------------------ what is asked
    def commanded(self, agent: str) -> Command | None:
        """The operator's command in force for ``agent`` (HOLD, RECALL or None), in the order
        received; a recall is final."""
        state: Command | None = None
        for action, targets in self.commands.values():
            if (targets and agent not in targets) or state is Command.RECALL:
                continue
            state = None if action == Command.RESUME else Command(action)
        return state

    def live(self, now: float, timeout_s: float) -> list[str]:
        """Peers heard within ``timeout_s`` of ``now``."""
        return [a for a, (_, at) in self.peers.items() if now - at <= timeout_s]

    def team(self, now: float, timeout_s: float) -> list[str]:
        """Ids planned together, sorted: this agent and every live peer no command holds or
        recalled and that is not on its way home or landed (a low battery)."""
        return sorted({
            self.me,
            *(a for a in self.live(now, timeout_s)
              if not self.commanded(a) and self.peers[a][0].mode not in LEFT_MODES),
        })  # fmt: skip

    def direct_peers(self, now: float, timeout_s: float) -> list[str]:
        """Live peers that say their own ground link is direct, sorted (relay candidates)."""
        return sorted(a for a in self.live(now, timeout_s) if self.peers[a][0].link == Link.DIRECT)

    def position(self, agent: str, t: int, own_cell: Cell, grid: GridInfo) -> Cell:
        """Where ``agent`` is when database step ``t`` is planned: its last drop before ``t``
        (or the cell a later plan moved it to without a drop), else this agent's ``own_cell``
        (for itself) or the peer's origin or last position, placed on ``grid`` (clipped: a
        peer just off the grid is planned from the edge)."""
        moved = self.moves.get(agent, {})
        earlier = {s: c for s, c in (self.drops.get(agent, {}) | moved).items() if s < t}
        if earlier:
            return earlier[max(earlier)]
        if agent == self.me:
            return own_cell
        if agent in self.origins:
            x, y = self.origins[agent]
        else:
            st = self.peers[agent][0]
            x, y = st.x_m, st.y_m
        return grid.cell_of(x, y)

    def estimate_before(self, start: float) -> FloodEstimate | None:
        """The newest estimate published before unix time ``start`` (None: none kept)."""
        before = [e for e in self.estimates if e.time < start]
        return before[-1] if before else None
