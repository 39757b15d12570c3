"""The mission clock's keep-up rule, on a fake clock (no process, no sleep)."""

from __future__ import annotations

import pytest

from swarm.errors import InputError
from swarm.world.clock import MissionTimeline

STEP = 90.0


def _timeline(scale: float = 30.0) -> MissionTimeline:
    return MissionTimeline(epoch=1000.0, time_scale=scale, step_s=STEP, steps=20)


def _unix(tl: MissionTimeline, mission_s: float) -> float:
    return tl.epoch + mission_s / tl.time_scale


def test_on_time_nothing_changes() -> None:
    tl = _timeline()
    now = _unix(tl, 5 * STEP + 1)
    assert tl.on_state("uav1", 5, now) is None
    assert tl.on_state("uav1", 4, now) is None  # one step behind is allowed
    assert tl.changes == []


def test_two_steps_behind_halves_the_scale_with_continuous_time() -> None:
    tl = _timeline()
    now = _unix(tl, 5 * STEP + 1)
    before = tl.mission_s(now)
    change = tl.on_state("uav1", 3, now)
    assert change is not None and change.time_scale == 15.0 and change.lag_steps == 2
    assert tl.mission_s(now) == pytest.approx(before)
    assert tl.mission_s(now + 1.0) == pytest.approx(before + 15.0)
    # a moment stamped before the change keeps the old clock's time
    assert tl.mission_s(now - 1.0) == pytest.approx(before - 30.0)
    # one change at a time: not again within two (new) steps
    assert tl.on_state("uav1", 3, now + 0.5) is None


def test_a_held_or_recalled_agent_is_not_behind_the_clock() -> None:
    for command, mode in (("hold", "hold"), ("recall", "rtl"), (None, "landed")):
        tl = _timeline()
        now = _unix(tl, 8 * STEP)
        assert tl.on_state("uav2", 3, now, mode=mode, command=command) is None
        # right after it resumes its state still shows the old step: not behind either
        assert tl.on_state("uav2", 3, now + 1.0, mode="transit", command="resume") is None
        # two steps of wall time later it would be
        later = now + 2 * STEP / tl.time_scale + 0.1
        assert tl.on_state("uav2", 3, later, mode="transit", command="resume") is not None
        # and another agent is judged on its own
        tl2 = _timeline()
        tl2.on_state("uav2", 3, now, mode="hold", command="hold")
        assert tl2.on_state("uav1", 3, now + 1.0) is not None


def test_keep_up_off_and_bad_settings() -> None:
    tl = MissionTimeline(epoch=0.0, time_scale=30.0, step_s=STEP, steps=20, keep_up=False)
    assert tl.on_state("uav1", 0, 10 * STEP / 30.0) is None
    with pytest.raises(InputError, match="time_scale > 0"):
        MissionTimeline(epoch=0.0, time_scale=0.0, step_s=STEP, steps=20)


def test_a_new_late_drop_halves_the_scale_once_and_the_first_count_is_a_baseline() -> None:
    tl = _timeline()
    now = _unix(tl, 5 * STEP + 1)
    # the first count heard is where this agent stands (a restart with persisted progress)
    assert tl.on_state("uav1", 5, now, late_drops=3) is None
    assert tl.on_state("uav1", 5, now + 0.1, late_drops=3) is None  # no new late drop
    change = tl.on_state("uav1", 5, now + 0.2, late_drops=4)  # on time, but late at the cell
    assert change is not None and change.reason == "late" and change.time_scale == 15.0
    assert change.as_json()["reason"] == "late"
    # not again within two (new) steps, even for another late drop of another agent
    assert tl.on_state("uav2", 5, now + 0.3, late_drops=0) is None
    assert tl.on_state("uav2", 5, now + 0.4, late_drops=1) is None
    # later, a further late drop slows it again; an agent that does not tell is judged on lag
    later = now + 0.2 + 2 * STEP / 15.0 + 0.1
    again = tl.on_state("uav1", 5, later, late_drops=5)
    assert again is not None and again.time_scale == 7.5
    t = later + 100.0
    on_time = int(tl.mission_s(t) // STEP)
    assert tl.on_state("uav3", on_time, t, late_drops=None) is None
