"""PX4's commander as the vehicle needs it: arming, mode changes, the offboard
proof-of-life rule and its failsafe, and the automatic disarms (DESIGN 5.4).

Pure and clock-free: every call takes the simulated time ``t`` (PX4 in lockstep runs
on simulation time too). Messages for the operator collect in :attr:`messages` as
``(severity, text)`` for the link to send as STATUSTEXT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labspec.px4_params import ParamTable
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.modes import FlightMode

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO = 0, 1, 2, 3, 4, 5, 6
FORCE_MAGIC = 21196

OFFBOARD_LOSS_ACTIONS = {
    0: modes.POSITION,
    1: FlightMode(modes.ALTCTL),
    2: FlightMode(modes.MANUAL),
    3: modes.RTL,
    4: modes.LAND,
    5: modes.HOLD,
}
"""COM_OBL_RC_ACT → mode; 6 (terminate) and 7 (disarm) stop the motors."""

AUTO_ENDS = (modes.LAND, modes.TAKEOFF, modes.RTL)
"""Modes that end by themselves (landed, at altitude, home)."""


@dataclass(frozen=True)
class Health:
    """What the pre-arm checks look at."""

    local_position_valid: bool
    tilt_deg: float
    landed: bool
    failure: str | None = None
    """An outstanding pre-arm check failure, as PX4 words it after ``Preflight Fail:``."""


class Commander:
    """Armed state, flight mode and failsafes of one vehicle."""

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.armed = False
        self.mode: FlightMode = modes.HOLD
        self.messages: list[tuple[int, str]] = []
        self.last_offboard_signal = -math.inf
        self.armed_at = -math.inf
        self.touchdown_at: float | None = None
        self.in_air_since_arming = False
        self.failsafe: str | None = None
        self.last_manual = -math.inf
        self.before_auto: FlightMode = modes.HOLD
        """The mode Land, Takeoff or Return was entered from: PX4 returns to it once it
        has disarmed (seen on PX4 SITL a70a558: Land from OFFBOARD ends in OFFBOARD)."""

    def airborne(self, t: float) -> None:
        """The vehicle starts in the air (a simulation begun in hover): armed, holding."""
        self.armed = True
        self.armed_at = t
        self.in_air_since_arming = True

    def say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text))

    # -- offboard ----------------------------------------------------------------------
    def offboard_signal(self, t: float) -> None:
        """A valid setpoint arrived: the proof of life PX4 needs (any SET_*)."""
        self.last_offboard_signal = t

    def offboard_available(self, t: float) -> bool:
        """PX4's ``ocm.timestamp + COM_OF_LOSS_T > now``."""
        return self.last_offboard_signal + self.params["COM_OF_LOSS_T"] > t

    # -- manual control ------------------------------------------------------------------
    def manual_signal(self, t: float) -> None:
        """MANUAL_CONTROL arrived (a ground station's joystick, or an RC through it)."""
        self.last_manual = t

    def manual_available(self, t: float) -> bool:
        """A manual control input PX4 takes (``COM_RC_IN_MODE`` 1–3: MAVLink's joystick)
        within ``COM_RC_LOSS_T``: the manual modes are possible."""
        takes_joystick = int(self.params["COM_RC_IN_MODE"]) in (1, 2, 3)
        return takes_joystick and self.last_manual + self.params["COM_RC_LOSS_T"] > t

    # -- commands ----------------------------------------------------------------------
    def request_mode(self, mode: FlightMode, t: float, health: Health) -> int:
        """DO_SET_MODE: ACCEPTED, or TEMPORARILY_REJECTED with the reason said."""
        if mode.name.startswith("MODE("):
            self.say(CRITICAL, f"Unknown mode {mode.main}/{mode.sub}")
            return DENIED
        if mode == self.mode:
            return ACCEPTED
        if mode.main in modes.NEEDS_RC and not self.manual_available(t):
            self.say(CRITICAL, f"Switching to {mode.name} is not possible: no RC")
            return TEMPORARILY_REJECTED
        if mode == modes.OFFBOARD_MODE and not self.offboard_available(t):
            self.say(CRITICAL, "Switching to Offboard is not possible: no signal")
            return TEMPORARILY_REJECTED
        if mode == modes.MISSION:
            self.say(CRITICAL, "Switching to Mission is not possible: no mission")
            return TEMPORARILY_REJECTED
        needs_position = mode in (modes.HOLD, modes.TAKEOFF, modes.RTL)
        if needs_position and not health.local_position_valid:
            self.say(CRITICAL, f"Switching to {mode.name} is not possible: no position")
            return TEMPORARILY_REJECTED
        if mode == modes.TAKEOFF and not self.armed:
            self.say(CRITICAL, "Takeoff denied: disarmed")
            return TEMPORARILY_REJECTED
        self.set_mode(mode)
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> None:
        if mode != self.mode:
            if mode in AUTO_ENDS and self.mode not in AUTO_ENDS:
                self.before_auto = self.mode
            self.mode = mode
            self.say(INFO, f"Mode: {mode.name}")

    def arm(self, t: float, health: Health, force: bool) -> int:
        if self.armed:
            return ACCEPTED
        if not force:
            reasons = []
            if not health.landed:
                reasons.append("not landed")
            if not health.local_position_valid and self.mode != modes.OFFBOARD_MODE:
                reasons.append("no valid local position")
            if health.tilt_deg > 30.0:
                reasons.append(f"tilted {health.tilt_deg:.0f} deg")
            if self.mode == modes.OFFBOARD_MODE and not self.offboard_available(t):
                reasons.append("no offboard signal")
            if self.mode == modes.LAND:
                reasons.append("in Land mode")
            if health.failure is not None:
                self.say(CRITICAL, f"Preflight Fail: {health.failure}")
                return DENIED
            if reasons:
                self.say(CRITICAL, "Arming denied: " + ", ".join(reasons))
                return DENIED
        self.armed = True
        self.armed_at = t
        self.touchdown_at = None
        self.in_air_since_arming = False
        self.failsafe = None
        self.say(INFO, "Armed" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, t: float, landed: bool, force: bool, reason: str = "") -> int:
        if not self.armed:
            return ACCEPTED
        if not (landed or force):
            self.say(CRITICAL, "Disarming denied: not landed")
            return DENIED
        self.armed = False
        self.say(INFO if not force else WARNING, "Disarmed" + (f": {reason}" if reason else ""))
        if self.mode in AUTO_ENDS:  # PX4 goes back to the mode Land was entered from
            self.set_mode(self.before_auto)
        elif self.mode == modes.OFFBOARD_MODE:
            self.set_mode(modes.HOLD)
        return ACCEPTED

    # -- time --------------------------------------------------------------------------
    def update(self, t: float, landed: bool) -> None:
        """Failsafes and timed disarms, once per vehicle tick."""
        if not self.armed:
            return
        if not landed:
            self.in_air_since_arming = True
            self.touchdown_at = None
        elif self.touchdown_at is None:
            self.touchdown_at = t
        preflight = self.params["COM_DISARM_PRFLT"]
        if not self.in_air_since_arming and preflight > 0 and t - self.armed_at > preflight:
            self.disarm(t, landed, force=False, reason="no takeoff within COM_DISARM_PRFLT")
            return
        after_land = self.params["COM_DISARM_LAND"]
        touchdown = self.touchdown_at
        landed_long = touchdown is not None and t - touchdown > after_land
        if self.in_air_since_arming and after_land > 0 and landed_long:
            self.disarm(t, landed, force=False, reason="landed")
            return
        if self.mode == modes.OFFBOARD_MODE and not self.offboard_available(t):
            self._offboard_lost(t, landed)
        elif self.mode.main in modes.NEEDS_RC and not self.manual_available(t):
            self.failsafe = "manual control lost"
            self.say(CRITICAL, "Failsafe: manual control lost, AUTO.LOITER")
            self.set_mode(modes.HOLD)

    def _offboard_lost(self, t: float, landed: bool) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        if action == 6:
            self.say(EMERGENCY, "Failsafe: offboard signal lost, terminating")
            self.disarm(t, landed, force=True, reason="offboard loss, terminate")
            return
        if action == 7:
            self.say(CRITICAL, "Failsafe: offboard signal lost, disarming")
            self.disarm(t, landed, force=True, reason="offboard loss")
            return
        target = OFFBOARD_LOSS_ACTIONS.get(action, modes.HOLD)
        if target.main in modes.NEEDS_RC and not self.manual_available(t):
            target = modes.HOLD  # no manual control: PX4 falls back to Hold
        self.failsafe = "offboard signal lost"
        self.say(CRITICAL, f"Failsafe: offboard signal lost, {target.name}")
        self.set_mode(target)
