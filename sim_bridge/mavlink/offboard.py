"""PX4's offboard rules: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED are a
proof of life for the commander's offboard-loss timer; attitude targets are flown at once,
body-rate targets integrated, position and velocity targets flown by the position
controller."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from groundctl.control.rotations import quat_multiply
from groundctl.control.types import Reference
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.navigator import TICK
from sim_bridge.mavlink.setpoints import PositionTarget, attitude_target, position_target
from sim_bridge.mavlink.wire import Link
from sim_bridge.sim import Setpoint


class OffboardRules:
    """Mixin of :class:`~sim_bridge.mavlink.vehicle.PX4Vehicle`: sets its ``offboard``
    target, ``last_attitude_target`` and ``rate_attitude``, and tells its ``receipts``
    (if any) when each attitude setpoint arrived; flies through
    :class:`~sim_bridge.mavlink.navigator.Navigator`'s ``_fly_to``."""

    def _on_attitude_target(self, link: Link, msg: Any) -> None:
        rates = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        thrust_body = list(getattr(msg, "thrust_body", (0.0, 0.0, 0.0)))
        target = attitude_target(msg.type_mask, list(msg.q), rates, msg.thrust, thrust_body)
        if not target.proof_of_life:
            link.stats.rejected += 1
            return
        if self.receipts is not None:
            self.receipts.send(getattr(msg, "received_at", math.nan), msg.q, msg.thrust)
        self.commander.offboard_signal(self.sim.time)
        self.offboard = target
        att = target.attitude if target.attitude is not None else np.array([1.0, 0.0, 0.0, 0.0])
        self.last_attitude_target = (msg.type_mask, att, target.body_rates, target.thrust or 0.0)
        if self.commander.mode == modes.OFFBOARD_MODE and self.commander.armed:
            self._send_setpoint(self._offboard_setpoint())

    def _on_position_target(self, link: Link, msg: Any) -> None:
        values = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz]
        target = position_target(
            msg.type_mask, msg.coordinate_frame, values, msg.yaw, msg.yaw_rate, self._yaw()
        )
        self.commander.offboard_signal(self.sim.time)
        self.offboard = target

    def _offboard_setpoint(self) -> Setpoint:
        target = self.offboard
        if isinstance(target, PositionTarget):
            return self._fly_offboard_position(target)
        if target is None or target.thrust is None:
            return self.last_setpoint
        if target.attitude is None:  # body rates only: integrate them into an attitude
            if self.rate_attitude is None:
                self.rate_attitude = self.sim.x[6:10].copy()
            w = target.body_rates * TICK / 2
            q = quat_multiply(self.rate_attitude, np.array([1.0, w[0], w[1], w[2]]))
            self.rate_attitude = q / np.linalg.norm(q)
            return Setpoint(self.rate_attitude.copy(), target.thrust, target.body_rates.copy())
        self.rate_attitude = None
        return Setpoint(target.attitude, target.thrust, target.body_rates.copy())

    def _fly_offboard_position(self, target: PositionTarget) -> Setpoint:
        if self.offboard_reference is None:
            self.offboard_reference = self.estimate.position.copy()
        if target.position is not None:
            self.offboard_reference = target.position.copy()
        elif target.velocity is not None:
            self.offboard_reference = self.offboard_reference + target.velocity * TICK
        yaw = target.yaw if target.yaw is not None else self.hold_yaw
        if target.yaw_rate is not None and target.yaw is None:
            self.hold_yaw = yaw = self.hold_yaw + target.yaw_rate * TICK
        ref = Reference(
            self.offboard_reference.copy(),
            target.velocity if target.velocity is not None else np.zeros(3),
            target.acceleration if target.acceleration is not None else np.zeros(3),
            yaw,
        )
        return self._fly_to(ref)
