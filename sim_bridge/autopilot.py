"""PX4 on the simulated vehicle, without the wire: the commander (arming, modes, the
offboard rules and failsafes), the navigator that flies Hold, Takeoff, Land and RTL with
PX4's own position controller (the control library's faithful PX4 PID), offboard
attitude and position targets, and the position estimate (DESIGN 5.4).

Pure and on simulated time: :class:`~sim_bridge.mavlink.vehicle.PX4Vehicle` puts it on
MAVLink, and the lockstep flight (:mod:`sim_bridge.lockstep`) drives it directly, so a
guard's hold and landing act in the simulator as they do on the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundctl.control.baselines.px4_pid import PX4PIDConfig
from groundctl.control.registry import make_controller
from groundctl.control.rotations import euler_from_quat, quat_from_euler, quat_multiply
from groundctl.control.types import OutputLimits, Reference, Vec, VehicleState
from labspec.px4_params import ParamTable
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.commander import ACCEPTED, CRITICAL, DENIED, INFO, Commander, Health
from sim_bridge.mavlink.estimator import Estimate, PositionEstimator
from sim_bridge.mavlink.modes import FlightMode
from sim_bridge.mavlink.setpoints import AttitudeTarget, PositionTarget
from sim_bridge.sim import Setpoint, Simulation

TICK = 0.01
FAILURE_REPEAT = 5.0
"""s between repeats of an outstanding preflight failure's STATUSTEXT while disarmed."""


@dataclass(frozen=True)
class SetupFaults:
    """A lab's set-up gone wrong on purpose, for the gates before arming to find."""

    estimate_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """m added to the vehicle's own position estimate (a local origin not the mocap's)."""
    preflight_failure: str | None = None
    """A pre-arm check that fails until the vehicle restarts, in PX4's words."""


"""s between commander/navigator updates (PX4's position controller runs at 100 Hz)."""


class Autopilot:
    """One vehicle's PX4: commands answer with a MAV_RESULT, :meth:`tick` runs the 100 Hz
    update and hands the inner loop its setpoint. A vehicle that starts on the ground
    starts disarmed; one that starts in the air, armed and holding."""

    def __init__(
        self, sim: Simulation, params: ParamTable, seed: int, faults: SetupFaults = SetupFaults()
    ) -> None:
        self.sim = sim
        self.faults = faults
        self.failure_said = -math.inf
        self.params = params
        self.model = sim.vehicle.known_model()
        self.commander = Commander(params)
        if not sim.landed:  # a simulation begun in the air: armed, in Hold
            self.commander.airborne(sim.time)
        self.sim.armed = self.commander.armed
        self.estimator = PositionEstimator(seed, offset=faults.estimate_offset)
        self.estimate = self._estimate()
        self.controller: Any = None
        """PX4's position controller, built when first needed (its parameters may change:
        set it to None to rebuild)."""
        self.controller_active = False
        self.hold_point = self.estimate.position.copy()
        self.hold_yaw = self.yaw()
        self.takeoff_altitude = 0.0
        self.reference_z = 0.0
        self.offboard: AttitudeTarget | PositionTarget | None = None
        self.offboard_reference: Vec | None = None
        self.rate_attitude: Vec | None = None
        self.last_setpoint = Setpoint(quat_from_euler(0.0, 0.0, self.hold_yaw), 0.0)

    # -- state -------------------------------------------------------------------------
    def yaw(self) -> float:
        return euler_from_quat(self.sim.x[6:10])[2]

    def _estimate(self) -> Estimate:
        return self.estimator.estimate(
            self.sim.time,
            self.sim.origin_position(),
            self.sim.origin_velocity(),
            int(self.params["EKF2_EV_CTRL"]),
            self.params["EKF2_EV_DELAY"],
        )

    def health(self) -> Health:
        roll, pitch, _ = euler_from_quat(self.sim.x[6:10])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))
        return Health(self.estimate.valid, tilt, self.sim.landed, self.faults.preflight_failure)

    # -- commands ----------------------------------------------------------------------
    def request_mode(self, mode: FlightMode) -> int:
        """DO_SET_MODE (and NAV_LAND, NAV_RETURN_TO_LAUNCH) through the commander's rules."""
        previous = self.commander.mode
        if mode == modes.TAKEOFF:
            self.prepare_takeoff(self.params["MIS_TAKEOFF_ALT"])
        result = self.commander.request_mode(mode, self.sim.time, self.health())
        if result == ACCEPTED and previous != self.commander.mode:
            if mode in (modes.HOLD, modes.POSITION):
                self._enter_hold()
            if mode == modes.LAND:
                self._enter_land()
            if mode == modes.OFFBOARD_MODE:
                self.offboard_reference = None
                self.rate_attitude = None
        return result

    def prepare_takeoff(self, altitude: float) -> None:
        """Climb to ``altitude`` m above the ground when Takeoff is entered."""
        self.takeoff_altitude = max(altitude, 0.5)
        self._enter_hold()
        self.reference_z = self.estimate.position[2]

    def takeoff(self, altitude: float) -> int:
        """NAV_TAKEOFF to ``altitude`` m above the ground."""
        if not self.commander.armed:
            self.commander.say(CRITICAL, "Takeoff denied: disarmed")
            return DENIED
        self.prepare_takeoff(altitude)
        return self.commander.request_mode(modes.TAKEOFF, self.sim.time, self.health())

    def arm(self, force: bool) -> int:
        result = self.commander.arm(self.sim.time, self.health(), force)
        self._after_arming(result)
        return result

    def disarm(self, force: bool) -> int:
        reason = "killed" if force else "commanded"
        result = self.commander.disarm(self.sim.time, self.sim.landed, force, reason)
        self._after_arming(result)
        return result

    def _after_arming(self, result: int) -> None:
        self.sim.armed = self.commander.armed
        armed_here = result == ACCEPTED and self.commander.armed
        if armed_here and self.commander.mode != modes.OFFBOARD_MODE:
            self._enter_hold()

    # -- offboard ----------------------------------------------------------------------
    def attitude_target(self, target: AttitudeTarget) -> bool:
        """SET_ATTITUDE_TARGET: flown at once in OFFBOARD; False if it is no proof of life
        (PX4 ignores a target without thrust)."""
        if not target.proof_of_life:
            return False
        self.commander.offboard_signal(self.sim.time)
        self.offboard = target
        if self.commander.mode == modes.OFFBOARD_MODE and self.commander.armed:
            self._send_setpoint(self._offboard_setpoint())
        return True

    def position_target(self, target: PositionTarget) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: flown by the position controller in OFFBOARD."""
        self.commander.offboard_signal(self.sim.time)
        self.offboard = target

    def _offboard_setpoint(self) -> Setpoint:
        target = self.offboard
        if target is not None and target.kind == "position":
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

    # -- time --------------------------------------------------------------------------
    def tick(self) -> None:
        """Every TICK: estimate, commander, and the setpoint for the next 10 ms."""
        self.estimate = self._estimate()
        failure = self.faults.preflight_failure
        if (
            failure
            and not self.commander.armed
            and self.sim.time >= self.failure_said + FAILURE_REPEAT
        ):
            self.failure_said = self.sim.time
            self.commander.say(CRITICAL, f"Preflight Fail: {failure}")
        before = self.commander.mode
        was_armed = self.commander.armed
        self.commander.update(self.sim.time, self.sim.landed)
        if self.commander.mode != before and self.commander.mode in (modes.HOLD, modes.POSITION):
            self._enter_hold()
        if self.commander.mode == modes.LAND and before != modes.LAND:
            self._enter_land()
        if (
            self.commander.armed
            and not self.estimate.valid
            and not self.sim.landed
            and self.commander.mode not in (modes.OFFBOARD_MODE, modes.LAND)
        ):
            self.commander.say(CRITICAL, "Failsafe: no local position, landing")
            self.commander.set_mode(modes.LAND)
            self.reference_z = self.estimate.position[2]
        self.sim.armed = self.commander.armed
        if not self.commander.armed:
            if was_armed:
                self.controller_active = False
            setpoint = self._idle()
        elif self.commander.mode == modes.OFFBOARD_MODE:
            setpoint = self._offboard_setpoint()
        else:
            self.offboard_reference = None
            setpoint = self._navigate()
        self._send_setpoint(setpoint)

    def _send_setpoint(self, setpoint: Setpoint) -> None:
        self.last_setpoint = setpoint
        self.sim.send(setpoint)

    # -- the navigator -----------------------------------------------------------------
    def _position_controller(self) -> Any:
        if self.controller is None:
            config = PX4PIDConfig(  # an offboard target's acceleration fed forward, as PX4
                hover_thrust=self.params["MPC_THR_HOVER"],
                reference_acceleration=True,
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
        controller.land_detector(not self.sim.landed)
        roll, pitch, yaw, thrust = controller.step(
            TICK, state, reference
        ).setpoint.attitude_thrust()
        return Setpoint.from_euler(roll, pitch, yaw, thrust)

    def _idle(self) -> Setpoint:
        self.controller_active = False
        return Setpoint(quat_from_euler(0.0, 0.0, self.yaw()), 0.0)

    def _enter_hold(self) -> None:
        self.hold_point = self.estimate.position.copy()
        self.hold_yaw = self.yaw()

    def _enter_land(self) -> None:
        self._enter_hold()
        self.reference_z = self.estimate.position[2]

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
