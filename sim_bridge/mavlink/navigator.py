"""PX4's internal modes (Hold, Takeoff, Land, RTL) flown by PX4's own position controller
(the faithful PX4 PID of the control library) on the vehicle's estimate."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from groundctl.control.baselines.px4_pid import PX4PIDConfig
from groundctl.control.registry import make_controller
from groundctl.control.rotations import quat_from_euler
from groundctl.control.types import OutputLimits, Reference, VehicleState
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.commander import INFO
from sim_bridge.sim import Setpoint

TICK = 0.01
"""s between commander/navigator updates (PX4's position controller runs at 100 Hz)."""


class Navigator:
    """Mixin of :class:`~sim_bridge.mavlink.vehicle.PX4Vehicle`: uses its ``sim``,
    ``estimate``, ``commander``, ``params``, ``model`` and the hold/takeoff/land references
    (``hold_point``, ``hold_yaw``, ``takeoff_altitude``, ``reference_z``)."""

    def _position_controller(self) -> Any:
        if self.controller is None:
            config = PX4PIDConfig(
                hover_thrust=self.params["MPC_THR_HOVER"],
                limits=OutputLimits(max_tilt=math.radians(self.params["MPC_TILTMAX_AIR"])),
            )
            self.controller = make_controller("px4-pid", self.model, TICK, config)
            self.controller_active = False
        return self.controller

    def _fly_to(self, reference: Reference) -> Setpoint:
        controller = self._position_controller()
        state = VehicleState(
            self.estimate.position, self.estimate.velocity, self.sim.x[6:10].copy()
        )
        if not self.controller_active:
            controller.reset(state, reference)
            self.controller_active = True
        sp = controller.step(TICK, state, reference).setpoint
        return Setpoint.from_euler(sp.roll, sp.pitch, sp.yaw, sp.thrust)

    def _idle(self) -> Setpoint:
        self.controller_active = False
        return Setpoint(quat_from_euler(0.0, 0.0, self._yaw()), 0.0)

    def _enter_hold(self) -> None:
        self.hold_point = self.estimate.position.copy()
        self.hold_yaw = self._yaw()

    def _navigate(self) -> Setpoint:
        """PX4's internal modes, flown by its own position controller."""
        mode, landed = self.commander.mode, self.sim.landed
        p = self.estimate.position
        if mode == modes.TAKEOFF:
            target = -self.takeoff_altitude
            self.reference_z = max(target, self.reference_z - self.params["MPC_TKO_SPEED"] * TICK)
            if abs(p[2] - target) < 0.1:
                self.commander.say(INFO, "Takeoff complete")
                self.commander.set_mode(modes.HOLD)
                self._enter_hold()
                self.hold_point[2] = target
            ref = Reference(
                np.array([self.hold_point[0], self.hold_point[1], self.reference_z]),
                yaw=self.hold_yaw,
            )
            return self._fly_to(ref)
        if landed and mode in (modes.HOLD, modes.LAND, modes.RTL, modes.OFFBOARD_MODE):
            return self._idle()
        if mode == modes.LAND:
            self.reference_z = min(self.reference_z + self.params["MPC_LAND_SPEED"] * TICK, 1.0)
            ref = Reference(
                np.array(
                    [self.hold_point[0], self.hold_point[1], max(self.reference_z, p[2] - 0.5)]
                ),
                np.array([0.0, 0.0, self.params["MPC_LAND_SPEED"]]),
                yaw=self.hold_yaw,
            )
            return self._fly_to(ref)
        if mode == modes.RTL:
            home = np.array([0.0, 0.0, -max(self.params["RTL_RETURN_ALT"], -p[2])])
            step = home - self.hold_point
            distance = float(np.linalg.norm(step))
            reach = self.params["MPC_XY_CRUISE"] * TICK
            if distance < 0.05:
                self.commander.set_mode(modes.LAND)
                self.reference_z = p[2]
            else:
                self.hold_point = self.hold_point + step * min(1.0, reach / distance)
            return self._fly_to(Reference(self.hold_point.copy(), yaw=self.hold_yaw))
        return self._fly_to(Reference(self.hold_point.copy(), yaw=self.hold_yaw))
