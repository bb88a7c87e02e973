"""``groundctl profile``'s accounting: exclusive time per part on an injected clock, and
the wrapping put back exactly as it was (own methods restored, inherited ones removed)."""

from __future__ import annotations

from typing import Any

from groundctl.bench import profile
from groundctl.bench.profile import PartTimer


class Clock:
    """A clock the test moves: each part "takes" the time it adds."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_part_called_from_another_is_taken_out_of_its_callers_time() -> None:
    clock = Clock()
    timer = PartTimer(clock)

    def physics() -> None:
        clock.now += 3.0

    timed_physics = timer.wrap("physics", physics)

    def core() -> None:
        clock.now += 1.0
        timed_physics()
        clock.now += 0.5
        timed_physics()

    timed_core = timer.wrap("core", core)
    timed_core()
    clock.now += 10.0  # outside every part: the loop's
    timed_physics()
    assert timer.seconds == {"physics": 9.0, "core": 1.5}
    assert timer.calls == {"physics": 3, "core": 1}
    assert sum(timer.seconds.values()) + 10.0 == clock.now  # the parts add up to the run


class Base:
    def command(self) -> str:
        return "base"

    def settle(self) -> str:
        return "settle"


class Own(Base):
    def command(self) -> str:
        return "own"


def test_profiling_wraps_each_part_and_puts_every_class_back(monkeypatch: Any) -> None:
    monkeypatch.setattr(profile, "PARTS", {"controller": ()})
    before = {cls: dict(vars(cls)) for cls in (Base, Own)}
    timer = PartTimer()
    with profile._patched(timer, [Own, Base]):
        assert Own().command() == "own" and Own().settle() == "settle"
        assert Base().command() == "base"
        assert "settle" in vars(Own)  # the inherited method, wrapped on the subclass
    assert timer.calls == {"controller": 3}
    assert {cls: dict(vars(cls)) for cls in (Base, Own)} == before
    assert Own().settle() == "settle" and Own().command() == "own"
