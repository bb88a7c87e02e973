"""Who is in charge of the vehicle (DESIGN 6.1): what groundctl asked of it, and whether
what it does is explained by that.

PX4 takes a mode from whoever asks (any ground station's DO_SET_MODE, an RC switch, its
own failsafes), and HEARTBEAT says the mode, not who set it. So groundctl keeps what it
asked for: a mode it asked for may take a heartbeat or two to show (the one before it is
tolerated meanwhile, for :data:`CONFIRM` s after the vehicle accepted), and a disarm is
explained only once groundctl has asked to land, hold or kill (the armed state counts
from when telemetry first shows it after groundctl asked to arm: an ACK can beat the
heartbeat that says so). Anything else means someone else is in charge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CONFIRM = 3.0
"""s after the vehicle accepted a mode for the heartbeat to show it (PX4 beats at 1 Hz;
MAVSDK gives OFFBOARD the same 3 s). A vehicle still in the old mode after that left the
new one again, by someone else's doing."""


@dataclass
class _Asked:
    mode: str
    accepted_at: float = math.inf
    """When the vehicle accepted it (inf: not yet)."""


class Authority:
    """The modes and the armed state groundctl expects, from what it asked."""

    def __init__(self) -> None:
        self.settled: str | None = None
        """The mode the vehicle is expected in (None: not judged yet)."""
        self.asked: list[_Asked] = []
        """Modes asked for and not yet shown, oldest first."""
        self.arm_asked = False
        self.armed = False
        """groundctl armed the vehicle and telemetry has shown it: a disarm it did not ask
        for is someone else's."""
        self.disarm_explained = False

    def take_charge(self, mode: str) -> None:
        """groundctl starts commanding (arming): the vehicle's mode now is the expected one."""
        self.settled = mode

    def ask(self, mode: str) -> None:
        """A mode command is sent: its mode may show from now on."""
        self.asked.append(_Asked(mode))

    def accepted(self, mode: str, now: float) -> None:
        for entry in self.asked:
            if entry.mode == mode and entry.accepted_at == math.inf:
                entry.accepted_at = now
                return

    def refused(self, mode: str) -> None:
        """The vehicle refused ``mode``: it stays in the mode it was in."""
        for entry in self.asked:
            if entry.mode == mode:
                self.asked.remove(entry)
                return

    def arming(self) -> None:
        """groundctl asked the vehicle to arm."""
        self.arm_asked = True

    def expect_disarm(self) -> None:
        """groundctl asked to land, hold or kill: the vehicle disarming is explained."""
        self.disarm_explained = True

    def judge(self, armed: bool, mode: str, now: float) -> str | None:
        """None if the vehicle does what groundctl asked; else what it does instead, as
        ``"HOLD by another source"``."""
        if self.arm_asked and armed:
            self.armed = True
        if self.armed and not armed and not self.disarm_explained:
            return "disarmed by another source"
        if self.settled is None:
            return None
        names = [entry.mode for entry in self.asked]
        if mode in names:  # shown: it and everything asked before it are settled
            self.settled = mode
            del self.asked[: names.index(mode) + 1]
            return None
        if mode != self.settled:
            return f"{mode} by another source"
        for entry in self.asked:
            if now - entry.accepted_at > CONFIRM:
                return f"{mode} by another source ({entry.mode} was accepted, never shown)"
        return None
