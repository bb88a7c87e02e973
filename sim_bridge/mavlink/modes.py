"""PX4 flight modes as MAVLink carries them (``px4_custom_mode.h``, HEARTBEAT.hpp).

``custom_mode = (sub << 24) | (main << 16)``; ``base_mode`` carries
CUSTOM_MODE_ENABLED, SAFETY_ARMED, and the flags pymavlink/MAVProxy need to decode the
mode: MANUAL_INPUT for manual modes, AUTO|GUIDED|STABILIZE for AUTO.* and OFFBOARD.
"""

from __future__ import annotations

from dataclasses import dataclass

MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6

CUSTOM_MODE_ENABLED = 1
TEST_ENABLED = 2
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
HIL_ENABLED = 32
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128


@dataclass(frozen=True)
class FlightMode:
    """A PX4 main mode and sub-mode."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        return (self.sub << 24) | (self.main << 16)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode:
        return cls((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @property
    def name(self) -> str:
        return MODE_NAMES.get((self.main, self.sub), f"MODE({self.main},{self.sub})")

    def base_mode(self, armed: bool) -> int:
        flags = CUSTOM_MODE_ENABLED | (SAFETY_ARMED if armed else 0)
        if self.main in (MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED):
            flags |= MANUAL_INPUT_ENABLED
            if self.main != MANUAL:
                flags |= STABILIZE_ENABLED
        if self.main in (AUTO, OFFBOARD):
            flags |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
        return flags


MODE_NAMES = {
    (MANUAL, 0): "MANUAL",
    (ALTCTL, 0): "ALTCTL",
    (POSCTL, 0): "POSCTL",
    (ACRO, 0): "ACRO",
    (STABILIZED, 0): "STABILIZED",
    (OFFBOARD, 0): "OFFBOARD",
    (AUTO, AUTO_READY): "AUTO.READY",
    (AUTO, AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (AUTO, AUTO_LOITER): "AUTO.LOITER",
    (AUTO, AUTO_MISSION): "AUTO.MISSION",
    (AUTO, AUTO_RTL): "AUTO.RTL",
    (AUTO, AUTO_LAND): "AUTO.LAND",
}

HOLD = FlightMode(AUTO, AUTO_LOITER)
TAKEOFF = FlightMode(AUTO, AUTO_TAKEOFF)
LAND = FlightMode(AUTO, AUTO_LAND)
RTL = FlightMode(AUTO, AUTO_RTL)
MISSION = FlightMode(AUTO, AUTO_MISSION)
POSITION = FlightMode(POSCTL)
OFFBOARD_MODE = FlightMode(OFFBOARD)

NEEDS_RC = frozenset({MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED})
"""Modes PX4 refuses without a manual control input (MANUAL_CONTROL, when
``COM_RC_IN_MODE`` takes it; sim-bridge holds the position where one is entered, as with
centred sticks)."""
