"""A vehicle that is its vehicle file: the identified attitude loop (exact, per
:class:`~groundctl.control.attitude_loop.LoopChannel`) over a point mass with its drag,
wind and the ground — what ``groundctl preflight`` flies lockstep flights on, through
the flight core and sim-bridge's PX4 (:mod:`sim_bridge.lockstep`), in place of the
6-DOF :class:`~sim_bridge.sim.Simulation` when the vehicle is known only by its file.

The translational plant is the prediction's (:mod:`groundctl.control.prediction`):
``v̇ = −z_b T/m + g e_z − d (v − w)`` horizontally dragged, the tilt and thrust realised
by the identified loop, the yaw as commanded. The vehicle may differ from its file (a
hover thrust, loop frequency or delay that is off: :class:`VehicleDifference`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from groundctl.control.attitude_loop import AttitudeLoopModel, LoopChannel, compiled_channel_step
from groundctl.control.jit import compiled
from groundctl.control.rotations import euler_from_quat, quat_from_euler
from groundctl.control.types import ConfigError, G, KnownModel, Vec, VehicleState
from groundctl.mission.vehicle_model import VehicleModel
from sim_bridge.disturbances.wind import ConstantWind, Dryden
from sim_bridge.sim import LOG_COLUMNS, Setpoint, SimulationLog


@dataclass(frozen=True)
class VehicleDifference:
    """How the flown vehicle differs from its file."""

    hover_thrust: float = 0.0
    """Fraction the true hover thrust is off (a mass or a T_max that is)."""
    natural_frequency: float = 0.0
    """Fraction the attitude loop's ω_n (order 1: 1/T) is off."""
    delay: float = 0.0
    """s added to the attitude loop's delay (at least 0 in all)."""

    def loop(self, model: AttitudeLoopModel) -> AttitudeLoopModel:
        scale = 1.0 + self.natural_frequency
        changed = dataclasses.replace(model, delay=max(0.0, model.delay + self.delay))
        if model.order == 2:
            return dataclasses.replace(changed, natural_frequency=model.natural_frequency * scale)
        return dataclasses.replace(changed, time_constant=model.time_constant / scale)


@dataclass(frozen=True)
class IdentifiedConfig:
    hover_thrust: float
    loop: AttitudeLoopModel
    difference: VehicleDifference = field(default_factory=VehicleDifference)
    rate_hz: float = 500.0
    """Steps per second (a multiple of the outer loop's rate)."""
    initial_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0
    transport_delay: float = 0.0
    """The loop's delay holds every delay on the way."""


def file_vehicle(
    vehicle: VehicleModel, outer_rate_hz: float, difference: VehicleDifference, seed: int
) -> IdentifiedVehicle:
    """The vehicle of a vehicle file (which must have its attitude loop), off it by
    ``difference``, stepped at the first multiple of the outer loop's rate from 400 Hz."""
    if vehicle.attitude_loop is None:
        raise ConfigError(f"{vehicle.source}: no attitude loop (groundctl identify writes it)")
    steps = max(1, math.ceil(400.0 / outer_rate_hz))
    config = IdentifiedConfig(
        vehicle.hover_thrust, vehicle.attitude_loop, difference, outer_rate_hz * steps, seed=seed
    )
    return IdentifiedVehicle(config)


class _Described:
    """What groundctl and sim-bridge's PX4 are told of the vehicle: its file."""

    def __init__(self, hover_thrust: float) -> None:
        self.hover_thrust = hover_thrust

    def known_model(self) -> KnownModel:
        return KnownModel(mass=1.0, max_thrust=G / self.hover_thrust)


class IdentifiedVehicle:
    """The vehicle of a vehicle file, on a simulated clock, driven as
    :class:`~sim_bridge.sim.Simulation` is by :func:`sim_bridge.lockstep.fly`."""

    def __init__(self, config: IdentifiedConfig) -> None:
        if not (math.isfinite(config.rate_hz) and config.rate_hz >= 100.0):
            raise ConfigError(f"identified vehicle rate must be >= 100 Hz, got {config.rate_hz}")
        self.config = config
        self.vehicle = _Described(config.hover_thrust)
        self.model = self.vehicle.known_model()
        true_hover = config.hover_thrust * (1.0 + config.difference.hover_thrust)
        self.lift = G / true_hover
        """m/s² at full thrust."""
        loop = config.difference.loop(config.loop)
        self.dt_inner = 1.0 / config.rate_hz
        self.roll = LoopChannel(loop, self.dt_inner, True, 0.0)
        self.pitch = LoopChannel(loop, self.dt_inner, True, 0.0)
        self.thrust = LoopChannel(loop, self.dt_inner, False, 0.0)
        self.drag = np.array([loop.drag, loop.drag, 0.0])
        self.time = 0.0
        self.step_index = 0
        self.poses = np.empty((0, 7))
        """Per step of the last :meth:`advance`: position (NED) and attitude at its end."""
        self.armed = True
        self.landed = True
        self.max_impact = 0.0
        self.x = np.zeros(13)
        self.x[0:3] = config.initial_position
        self.x[6] = 1.0
        self.command = (0.0, 0.0, 0.0, 0.0)
        """Roll, pitch, yaw (rad) and normalised thrust commanded."""
        self.wind: dict[str, ConstantWind | Dryden] = {}

    # -- what the autopilot and the flight see -------------------------------------------
    def origin_position(self) -> Vec:
        return self.x[0:3].copy()

    def origin_velocity(self) -> Vec:
        return self.x[3:6].copy()

    def state(self) -> VehicleState:
        return VehicleState(self.x[0:3].copy(), self.x[3:6].copy(), self.x[6:10].copy())

    def send(self, setpoint: Setpoint) -> None:
        roll, pitch, yaw = euler_from_quat(setpoint.attitude)
        self.command = (roll, pitch, yaw, setpoint.thrust)

    def apply_disturbance_param(
        self,
        name: str,
        values: dict[str, float],
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        seed: int = 0,
    ) -> None:
        """Wind (``SIM_WIND_*``) and turbulence (``SIM_TURB_W20``); the others act on a
        rigid body this vehicle does not have, and are refused."""
        if name.startswith("SIM_WIND_"):
            wind = (values["SIM_WIND_N"], values["SIM_WIND_E"], values["SIM_WIND_D"])
            self.wind.pop("wind", None)
            if any(wind):
                self.wind["wind"] = ConstantWind(wind, name="wind")
        elif name == "SIM_TURB_W20":
            self.wind.pop("turbulence", None)
            if values[name]:
                self.wind["turbulence"] = Dryden(w20=values[name], seed=seed, name="turbulence")
        else:
            raise ConfigError(f"{name}: a vehicle known by its file has wind and turbulence only")

    def log(self, outer: dict[str, Vec] | None = None) -> SimulationLog:
        """The outer rows only: this vehicle keeps no inner rows."""
        empty = np.empty((0, LOG_COLUMNS))
        widths = {"t": 0, "reference": 3, "setpoint": 4, "f_hat": 3, "f_true": 3,
                  "f_true_realised": 3}  # fmt: skip
        rows = outer or {k: np.empty((0, w)) if w else np.empty(0) for k, w in widths.items()}
        return SimulationLog.from_rows(empty, rows, self.max_impact)

    # -- running -------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Run ``duration`` s (whole steps) on the current setpoint; :attr:`poses` holds
        the position and attitude at the end of each step."""
        count = max(1, round(duration / self.dt_inner))
        times: Vec = (self.step_index + np.arange(count, dtype=np.float64)) * self.dt_inner
        wind = np.zeros((count, 3))
        for source in self.wind.values():
            wind += source.sample(times)
        self.poses = np.empty((count, 7))
        roll_c, pitch_c, yaw, thrust_c = self.command
        self.landed, impact = _advance_identified(
            *self.roll.arrays(), *self.pitch.arrays(), *self.thrust.arrays(), self.x,
            roll_c, pitch_c, yaw, thrust_c, self.lift, self.drag, wind, self.dt_inner,
            self.armed, self.landed, self.poses,
        )  # fmt: skip
        self.max_impact = max(self.max_impact, impact)
        self.step_index += count
        self.time = self.step_index * self.dt_inner


def advance_identified(
    r_phi_e: Vec,
    r_gamma_e: Vec,
    r_phi_l: Vec,
    r_gamma_l: Vec,
    r_x: Vec,
    r_queue: Vec,
    r_head: Vec,
    r_work: Vec,
    p_phi_e: Vec,
    p_gamma_e: Vec,
    p_phi_l: Vec,
    p_gamma_l: Vec,
    p_x: Vec,
    p_queue: Vec,
    p_head: Vec,
    p_work: Vec,
    t_phi_e: Vec,
    t_gamma_e: Vec,
    t_phi_l: Vec,
    t_gamma_l: Vec,
    t_x: Vec,
    t_queue: Vec,
    t_head: Vec,
    t_work: Vec,
    x: Vec,
    roll_c: float,
    pitch_c: float,
    yaw: float,
    thrust_c: float,
    lift: float,
    drag: Vec,
    wind: Vec,
    dt: float,
    armed: bool,
    landed: bool,
    poses: Vec,
) -> tuple[bool, float]:
    """``wind.shape[0]`` steps on a held command: the roll, pitch and thrust channels
    (:func:`~groundctl.control.attitude_loop.channel_step`, their arrays in that order),
    ``v̇ = −z_b T lift + g e_z − d (v − w)`` integrated exactly for the step's constant
    acceleration, the ground holding a landed vehicle and catching one that comes down.
    Returns the landed state and the largest touchdown speed (m/s)."""  # fmt: skip
    impact = 0.0
    for k in range(wind.shape[0]):
        roll = _channel_step(r_phi_e, r_gamma_e, r_phi_l, r_gamma_l, r_x, r_queue, r_head,
                             r_work, roll_c)  # fmt: skip
        pitch = _channel_step(p_phi_e, p_gamma_e, p_phi_l, p_gamma_l, p_x, p_queue, p_head,
                              p_work, pitch_c)  # fmt: skip
        thrust = 0.0
        if armed:
            realised = _channel_step(t_phi_e, t_gamma_e, t_phi_l, t_gamma_l, t_x, t_queue,
                                     t_head, t_work, thrust_c)  # fmt: skip
            thrust = min(max(realised, 0.0), 1.0)
        q = _quat_from_euler(roll, pitch, yaw)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        body_z = (cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp)
        accel = np.empty(3)
        for i in range(3):
            accel[i] = -body_z[i] * thrust * lift + (G if i == 2 else 0.0)
            accel[i] -= drag[i] * (x[3 + i] - wind[k, i])
        if landed and accel[2] >= 0.0:  # on the ground: the ground holds it
            x[3:6] = 0.0
            x[2] = min(x[2], 0.0)
            x[6:10] = _quat_from_euler(0.0, 0.0, yaw)
        else:
            landed = False
            for i in range(3):
                x[i] += x[3 + i] * dt + 0.5 * accel[i] * dt * dt
                x[3 + i] += accel[i] * dt
            if x[2] >= 0.0 and x[5] > 0.0:  # touched down
                impact = max(impact, x[5])
                x[2] = 0.0
                x[3:6] = 0.0
                landed = True
            x[6:10] = q
        poses[k, 0:3] = x[0:3]
        poses[k, 3:7] = x[6:10]
    return landed, impact


_channel_step = compiled_channel_step
_quat_from_euler = compiled(quat_from_euler)
_advance_identified = compiled(advance_identified)
