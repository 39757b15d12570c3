"""The mission clock the world serves, and its keep-up rule (pure: time is passed in).

Mission time runs ``time_scale`` mission seconds per wall second from ``epoch``
(unix time of mission time 0). When an agent's state shows it two planning
steps or more behind the clock, or a new late drop (its count of drops not at
the planned cell in time went up: it planned too slowly to fly there), the
machine cannot keep up with the time scale: :meth:`MissionTimeline.on_state`
halves the time scale, keeping mission time continuous: a moment stamped
before a change is still timed by the clock of its moment
(:meth:`MissionTimeline.mission_s`). Many agents on few cores are late before
they are two steps behind: each plans the whole team's step.

An agent the operator holds or recalls is not behind the clock: its plan
step stands still on purpose. Nor is it for two steps after it resumes (its
state catches up with the plan a step later).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarm.errors import InputError

__all__ = ["OPERATOR_STOPS", "STOPPED_MODES", "ClockChange", "MissionTimeline"]

#: operator commands that stop an agent on purpose
OPERATOR_STOPS = frozenset({"hold", "recall"})
#: flight modes of an agent that is not flying the mission's steps
STOPPED_MODES = frozenset({"hold", "rtl", "landed"})


@dataclass(frozen=True)
class ClockChange:
    """One slow-down: when (mission s), for whom, how far behind, the new time scale, why.

    ``reason`` is ``"behind"`` (two steps or more behind the clock) or ``"late"``
    (a new late drop).
    """

    at_mission_s: float
    agent: str
    lag_steps: int
    time_scale: float
    reason: str = "behind"

    def why(self) -> str:
        """The cause in words, for a log line."""
        if self.reason == "late":
            return "dropped late (not at the planned cell in time)"
        return f"is {self.lag_steps} steps behind the clock"

    def as_json(self) -> dict[str, object]:
        return {"at_mission_s": round(self.at_mission_s, 1), "agent": self.agent,
                "lag_steps": self.lag_steps, "time_scale": self.time_scale,
                "reason": self.reason}  # fmt: skip


@dataclass
class MissionTimeline:
    """The clock's segments and the keep-up rule.

    Parameters
    ----------
    epoch : float
        Unix time of mission time 0, s.
    time_scale : float
        Mission seconds per wall second, > 0.
    step_s : float
        Length of a planning step, mission s, > 0.
    steps : int
        Planning steps of the mission, >= 1.
    keep_up : bool
        Whether to slow down at all.
    """

    epoch: float
    time_scale: float
    step_s: float
    steps: int
    keep_up: bool = True
    changes: list[ClockChange] = field(default_factory=list)
    #: (unix time from which it holds, epoch, scale) of each clock
    segments: list[tuple[float, float, float]] = field(default_factory=list)
    _last_change: float = -float("inf")
    _stopped_at: dict[str, float] = field(default_factory=dict)
    _late: dict[str, int] = field(default_factory=dict)  # agent -> late drops last heard

    def __post_init__(self) -> None:
        if not (self.time_scale > 0 and self.step_s > 0 and self.steps >= 1):
            raise InputError(
                f"clock: need time_scale > 0, step_s > 0, steps >= 1; got "
                f"{self.time_scale}, {self.step_s}, {self.steps}"
            )
        self.segments = [(-float("inf"), float(self.epoch), float(self.time_scale))]

    def mission_s(self, unix: float) -> float:
        """Mission time of the unix time ``unix``, by the clock in force at that moment."""
        _, e, k = next(seg for seg in reversed(self.segments) if seg[0] <= unix)
        return (unix - e) * k

    def on_state(
        self,
        agent: str,
        plan_step: int,
        now: float,
        *,
        mode: str = "",
        command: str | None = None,
        late_drops: int | None = None,
    ) -> ClockChange | None:
        """Hear an agent's state at unix time ``now``; the change it causes, if any.

        ``late_drops`` is the agent's count of late drops (None: not told); a
        rise since its last state is a sign of not keeping up, as is a lag of
        two steps. The first count heard from an agent is its baseline.
        """
        if not self.keep_up:
            return None
        late = False
        if late_drops is not None:
            late = late_drops > self._late.get(agent, late_drops)
            self._late[agent] = late_drops
        settle = 2.0 * self.step_s / self.time_scale  # give a change two (new) steps
        if command in OPERATOR_STOPS or mode in STOPPED_MODES:
            self._stopped_at[agent] = now
        if now - self._stopped_at.get(agent, -float("inf")) < settle:
            return None
        tau = self.mission_s(now)
        step = int(tau // self.step_s)
        lag = step - int(plan_step)
        if not (0 <= step < self.steps and (lag >= 2 or late) and self.time_scale > 1.0):
            return None
        if now - self._last_change < settle:
            return None
        new = max(1.0, self.time_scale / 2.0)
        self.epoch, self.time_scale = now - tau / new, new
        self.segments.append((now, self.epoch, self.time_scale))
        self._last_change = now
        change = ClockChange(tau, agent, lag, new, "behind" if lag >= 2 else "late")
        self.changes.append(change)
        return change
