"""COMMAND_LONG / COMMAND_INT as PX4 answers them: one ACK per command, the requested
message after its ACK, mode changes through the commander's rules."""

from __future__ import annotations

import math
import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from labspec.ranges import OutOfRangeError, check
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.commander import (
    ACCEPTED,
    CRITICAL,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    UNSUPPORTED,
)
from sim_bridge.mavlink.modes import FlightMode
from sim_bridge.mavlink.wire import Link

MIN_INTERVAL_US, MAX_INTERVAL_US = 1000.0, 1.0e8
"""SET_MESSAGE_INTERVAL's accepted range: at most 1 kHz, at least every 100 s."""


class CommandHandling:
    """Mixin of :class:`~sim_bridge.mavlink.vehicle.PX4Vehicle`: the handlers are looked
    up in its ``_COMMANDS``; they go to its ``autopilot`` and the stream builders
    (``_BUILDERS``)."""

    def _on_command(self, link: Link, msg: Any) -> None:
        if self.receipts is not None:
            self.receipts.send_command(getattr(msg, "received_at", math.nan), msg)
        command = msg.command
        params = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            params += [float(msg.x), float(msg.y), msg.z]
        else:
            params += [msg.param5, msg.param6, msg.param7]
        handler = self._COMMANDS.get(command)
        self._after_ack: list[Any] = []
        result = UNSUPPORTED if handler is None else handler(self, link, params)
        self._ack(link, msg, result)
        for reply in self._after_ack:  # the requested message follows its ACK, as PX4 does
            link.send(reply)
        self._flush_messages()

    def _ack(self, link: Link, msg: Any, result: int) -> None:
        link.send(
            link.conn.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _cmd_set_mode(self, link: Link, p: list[float]) -> int:
        if not (math.isfinite(p[0]) and int(p[0]) & modes.CUSTOM_MODE_ENABLED):
            self.commander.say(CRITICAL, "DO_SET_MODE: custom mode flag not set")
            return DENIED
        if not (math.isfinite(p[1]) and math.isfinite(p[2])):
            return DENIED
        mode = FlightMode(int(p[1]) & 0xFF, int(p[2]) & 0xFF)
        return self._request_mode(mode)

    def _request_mode(self, mode: FlightMode) -> int:
        return self.autopilot.request_mode(mode)

    def _cmd_arm(self, link: Link, p: list[float]) -> int:
        force = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
        if p[0] == 1.0:
            return self.autopilot.arm(force)
        if p[0] == 0.0:
            return self.autopilot.disarm(force)
        return DENIED

    def _cmd_takeoff(self, link: Link, p: list[float]) -> int:
        if not self.commander.armed:
            self.commander.say(CRITICAL, "Takeoff denied: disarmed")
            return DENIED
        altitude = self.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(p[6]):
            altitude = p[6] - self.options.home[2]
            try:
                check("position", altitude, "Takeoff altitude")
            except OutOfRangeError as err:
                self._refuse(err.reason)
                return DENIED
        return self.autopilot.takeoff(altitude)

    def _cmd_land(self, link: Link, p: list[float]) -> int:
        return self._request_mode(modes.LAND)

    def _cmd_rtl(self, link: Link, p: list[float]) -> int:
        return self._request_mode(modes.RTL)

    def _cmd_message_interval(self, link: Link, p: list[float]) -> int:
        name = self._message_name(p[0])
        if name is None or name not in self._BUILDERS:
            return UNSUPPORTED
        if not (p[1] in (-1.0, 0.0) or MIN_INTERVAL_US <= p[1] <= MAX_INTERVAL_US):
            self._refuse("SET_MESSAGE_INTERVAL: interval out of range")
            return DENIED
        link.set_interval(name, p[1])
        return ACCEPTED

    def _cmd_request_message(self, link: Link, p: list[float]) -> int:
        name = self._message_name(p[0])
        if name == "AUTOPILOT_VERSION":
            self._after_ack.append(self._autopilot_version(link))
            return ACCEPTED
        if name is None or name not in self._BUILDERS:
            return UNSUPPORTED
        try:
            self._after_ack.append(self._BUILDERS[name](self, link))
        except (struct.error, OverflowError, ValueError, TypeError):
            self.stream_errors += 1
            return FAILED
        return ACCEPTED

    def _cmd_capabilities(self, link: Link, p: list[float]) -> int:
        self._after_ack.append(self._autopilot_version(link))
        return ACCEPTED

    @staticmethod
    def _message_name(value: float) -> str | None:
        if not math.isfinite(value):
            return None
        cls = mavlink.mavlink_map.get(int(value))
        return None if cls is None else cls.msgname
