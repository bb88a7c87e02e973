"""The lockstep simulation: vehicle + disturbances + inner loop (+ an outer loop and a
trajectory), on a simulated clock, deterministic for a seed (DESIGN 5).

The compiled :func:`advance_vehicle` runs the inner loop at its rate and the RK4
physics at ``physics_hz`` between outer-loop ticks; Python handles what happens at tick
granularity — the outer controller, the setpoint transport delay, scheduled events
(wind sources on/off, payload attach/release, motor faults) and the uniform wind.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from groundctl.control.jit import compiled
from groundctl.control.rotations import quat_from_euler
from groundctl.control.types import (
    ConfigError,
    G,
    Vec,
    VehicleState,
)
from labspec.vehicle import PRESETS, Vehicle
from sim_bridge.disturbances.payloads import RigidPayload, SlungPayload, airframe
from sim_bridge.disturbances.wind import (
    FAN_COLUMNS,
    TUNNEL_COLUMNS,
    ConstantWind,
    Dryden,
    FanJet,
    UniformSource,
    WindSource,
    WindTunnel,
    spatial_wind,
)
from sim_bridge.dynamics import quadrotor as body
from sim_bridge.dynamics.quadrotor import Airframe, origin_position, origin_velocity
from sim_bridge.inner import attitude as inner
from sim_bridge.inner.attitude import InnerLoopConfig, inner_gains
from sim_bridge.inner.sensors import SENSED_SIZE, InnerSensors, SensorSampler, sense_compiled

Payload = RigidPayload | SlungPayload

_spatial_wind = compiled(spatial_wind)
_origin_position = compiled(origin_position)
_origin_velocity = compiled(origin_velocity)

# Columns of one logged row per inner-loop step.
C_T, C_POS, C_VEL, C_QUAT, C_RATE, C_ROTOR, C_THROTTLE, C_WIND, C_LOAD = (
    0,
    1,
    4,
    7,
    11,
    14,
    18,
    22,
    25,
)
C_INNER, C_THRUST_SP, C_LANDED = 28, 28 + inner.ROW_SIZE, 29 + inner.ROW_SIZE
C_TENSION = 30 + inner.ROW_SIZE
LOG_COLUMNS = 31 + inner.ROW_SIZE


def advance_vehicle(
    g: Vec,
    s: Vec,
    x: Vec,
    af: Airframe,
    fans: Vec,
    tunnels: Vec,
    uniform_wind: Vec,
    q_d: Vec,
    thrust: float,
    rate_ff: Vec,
    t0: float,
    dt_inner: float,
    substeps: int,
    landed: bool,
    armed: bool,
    history: Vec,
    head: Vec,
    noise: Vec,
    log: Vec,
    poses: Vec,
    work: Vec,
) -> tuple[bool, float]:
    """Run ``log.shape[0]`` inner steps of ``substeps`` RK4 steps each from time ``t0``
    under a fixed setpoint; ``uniform_wind`` has one row per physics step, ``noise`` one
    per inner step (the loop's measurement, with the lag line ``history``/``head``: see
    :func:`sim_bridge.inner.sensors.sense`). Disarmed, the motors get zero throttle and
    the inner loop waits reset. ``poses`` gets, per step, the body origin's position and
    attitude at its end (what a mocap frame taken then sees). Returns the landed state
    and the largest touchdown speed (m/s) seen."""
    dt = dt_inner / substeps
    throttle = np.zeros(4)
    wind = np.zeros(3)
    sensed = np.empty(SENSED_SIZE)
    impact_max = 0.0
    for k in range(log.shape[0]):
        row = log[k]
        sense_compiled(x, history, head, noise[k], sensed)
        inner.inner_step_compiled(
            g, s, x, sensed, q_d, thrust, rate_ff, dt_inner, landed, throttle, row[C_INNER:]
        )
        if not armed:
            throttle[:] = 0.0
            s[inner.S_READY] = 0.0
        row[C_T] = t0 + k * dt_inner
        row[C_POS : C_POS + 3] = _origin_position(x, af)
        row[C_VEL : C_VEL + 3] = _origin_velocity(x, af)
        row[C_QUAT : C_QUAT + 4] = x[body.QUAT : body.QUAT + 4]
        row[C_RATE : C_RATE + 3] = x[body.RATE : body.RATE + 3]
        row[C_ROTOR : C_ROTOR + 4] = x[body.ROTOR : body.ROTOR + 4]
        row[C_THROTTLE : C_THROTTLE + 4] = throttle
        row[C_LOAD : C_LOAD + 3] = x[body.LOAD_POS : body.LOAD_POS + 3]
        row[C_THRUST_SP] = thrust
        row[C_LANDED] = 1.0 if landed else 0.0
        for i in range(substeps):
            n = k * substeps + i
            wind[:] = uniform_wind[n]
            _spatial_wind(x[body.POS : body.POS + 3], fans, tunnels, wind)
            if i == 0:
                row[C_WIND : C_WIND + 3] = wind
            landed, impact, tension = body.rk4_step(x, throttle, wind, af, dt, landed, work)
            if i == 0:
                row[C_TENSION] = tension
            impact_max = max(impact_max, impact)
        poses[k, 0:3] = _origin_position(x, af)
        poses[k, 3:7] = x[body.QUAT : body.QUAT + 4]
    return landed, impact_max


_advance_vehicle = compiled(advance_vehicle)


@dataclass(frozen=True)
class Setpoint:
    """What PX4 receives offboard: attitude (quaternion body FRD → NED), normalised
    thrust in [0, 1], and optional body-rate feed-forward (rad/s)."""

    attitude: Vec
    thrust: float
    body_rates: Vec | None = None

    def __post_init__(self) -> None:
        q = np.asarray(self.attitude, dtype=np.float64)
        norm = math.sqrt(sum(v * v for v in q.tolist())) if q.shape == (4,) else math.nan
        if not (abs(norm - 1.0) <= 1e-3):  # also catches NaN and Inf
            raise ConfigError(f"setpoint attitude must be a finite unit quaternion, got {q}")
        if not (math.isfinite(self.thrust) and 0.0 <= self.thrust <= 1.0):
            raise ConfigError(f"setpoint thrust must be in [0, 1], got {self.thrust!r}")
        rates = self.body_rates
        if rates is not None and not math.isfinite(sum(np.asarray(rates, float).tolist())):
            raise ConfigError(f"setpoint body rates must be finite, got {self.body_rates}")

    @classmethod
    def from_euler(cls, roll: float, pitch: float, yaw: float, thrust: float) -> Setpoint:
        return cls(quat_from_euler(roll, pitch, yaw), thrust)


# Scheduled events.
@dataclass(frozen=True)
class AddWind:
    source: WindSource


@dataclass(frozen=True)
class RemoveWind:
    name: str


@dataclass(frozen=True)
class AttachPayload:
    name: str
    payload: Payload


@dataclass(frozen=True)
class ReleasePayload:
    name: str


@dataclass(frozen=True)
class MotorFault:
    """Motor ``motor`` (1–4, PX4 order) keeps ``efficiency`` of its thrust and moment."""

    motor: int
    efficiency: float

    def __post_init__(self) -> None:
        if self.motor not in (1, 2, 3, 4):
            raise ConfigError(f"motor fault: motor must be 1..4, got {self.motor!r}")
        if not (0.0 <= self.efficiency <= 1.0):
            raise ConfigError(f"motor fault: efficiency must be in [0, 1], got {self.efficiency!r}")


Event = AddWind | RemoveWind | AttachPayload | ReleasePayload | MotorFault


@dataclass(frozen=True)
class SimulationConfig:
    """A simulated flight's fixed setup; ``events`` are ``(time_s, event)`` pairs."""

    vehicle: Vehicle = field(default_factory=lambda: PRESETS["standard"])
    design_vehicle: Vehicle | None = None
    """The vehicle the inner loop (gains, mixer, thrust scale) and the known model of the
    lumped disturbance are designed for; ``None``: the flown ``vehicle``. Different from
    it, the difference is model error (:meth:`labspec.vehicle.Vehicle.with_errors`)."""
    physics_hz: float = 1000.0
    inner: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    transport_delay: float = 0.0
    """s between a setpoint leaving the controller and reaching the inner loop."""
    wind: tuple[WindSource, ...] = ()
    payloads: tuple[tuple[str, Payload], ...] = ()
    events: tuple[tuple[float, Event], ...] = ()
    initial_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """NED of the body origin; on the ground unless ``airborne``."""
    initial_yaw: float = 0.0
    airborne: bool = False
    """Start in hover (rotors at hover speed) instead of landed."""
    translation_locked: bool = False
    """On a stand: translation fixed, attitude free (the wind-tunnel experiment)."""
    stand_pivot: tuple[float, float, float] | None = None
    """The point the stand holds (FRD, m, from the body origin): the vehicle turns about
    it, and its weight makes a moment. ``None``: the CoG (no gravity moment)."""
    inner_sensors: InnerSensors = field(default_factory=InnerSensors)
    """The inner loop's gyro and attitude noise and estimator lag (default: exact)."""
    seed: int = 0

    def __post_init__(self) -> None:
        substeps = self.physics_hz / self.inner.rate_hz
        if not (math.isfinite(self.physics_hz) and self.physics_hz >= 1000.0):
            raise ConfigError(f"physics_hz must be >= 1000, got {self.physics_hz!r}")
        if abs(substeps - round(substeps)) > 1e-9:
            raise ConfigError(
                f"physics_hz ({self.physics_hz:g}) must be a multiple of the inner loop rate "
                f"({self.inner.rate_hz:g} Hz)"
            )
        if not (math.isfinite(self.transport_delay) and 0.0 <= self.transport_delay <= 1.0):
            raise ConfigError(f"transport_delay must be in [0, 1] s, got {self.transport_delay!r}")
        names = [n for n, _ in self.payloads]
        if len(set(names)) != len(names):
            raise ConfigError(f"payload names must be unique, got {names}")
        if sum(isinstance(p, SlungPayload) for _, p in self.payloads) > 1:
            raise ConfigError("at most one slung payload at a time")
        for t, _ in self.events:
            if not (math.isfinite(t) and t >= 0.0):
                raise ConfigError(f"event times must be finite and >= 0 s, got {t!r}")
        if self.stand_pivot is not None and not self.translation_locked:
            raise ConfigError("stand_pivot needs translation_locked (the vehicle on its stand)")


INNER_FIELDS = (
    "t", "position", "velocity", "attitude", "rates", "rotor_speed", "throttle", "wind",
    "load_position", "cable_tension", "euler", "euler_ref", "torque", "f_hat_attitude",
    "f_true_attitude", "saturation", "thrust_setpoint", "landed",
)  # fmt: skip
"""The :class:`SimulationLog` fields with a row per inner-loop step."""


@dataclass(frozen=True)
class SimulationLog:
    """Time series of one flight, NED/FRD, SI.

    Inner-loop rows (``t``): body-origin ``position``, ``velocity``, ``attitude``
    (quaternion), body ``rates``, rotor speeds, motor throttles, wind at the vehicle,
    load position and cable tension (N), and the inner loop's Euler angles (as it measures
    them; :attr:`true_euler` has the truth's), references,
    applied torques (N·m), ``f_hat_attitude`` and ``f_true_attitude`` (eq. 7's lumped disturbance,
    rad/s², the truth over the step ending at that row), mixer saturation flags.
    Outer-loop rows (``t_outer``): reference position, sent setpoint (roll, pitch, yaw,
    thrust), ``f_hat_velocity`` and ``f_true_velocity`` (eq. 6's lumped disturbance,
    m/s², the truth over the tick ending at that row, NaN on the first, with ``b u`` the
    commanded virtual control) and ``f_true_velocity_realised`` (the same with ``u``
    realised along the true attitude at the tick: the observers' two readings).
    """

    t: Vec
    position: Vec
    velocity: Vec
    attitude: Vec
    rates: Vec
    rotor_speed: Vec
    throttle: Vec
    wind: Vec
    load_position: Vec
    cable_tension: Vec
    euler: Vec
    euler_ref: Vec
    torque: Vec
    f_hat_attitude: Vec
    f_true_attitude: Vec
    saturation: Vec
    thrust_setpoint: Vec
    landed: npt.NDArray[np.bool_]
    t_outer: Vec
    reference: Vec
    setpoint: Vec
    f_hat_velocity: Vec
    f_true_velocity: Vec
    f_true_velocity_realised: Vec
    max_impact_speed: float

    @property
    def true_euler(self) -> Vec:
        """ZYX roll, pitch, yaw (rad, n × 3) of the true attitude."""
        w, x, y, z = self.attitude.T
        return np.column_stack([
            np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)),
            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
        ])  # fmt: skip

    def between(self, start: float, end: float) -> SimulationLog:
        """The inner-loop rows with ``start <= t <= end`` (the outer rows as they are)."""
        keep = (self.t >= start - 1e-9) & (self.t <= end + 1e-9)
        return replace(self, **{name: getattr(self, name)[keep] for name in INNER_FIELDS})

    @classmethod
    def from_rows(cls, rows: Vec, outer: dict[str, Vec], impact: float) -> SimulationLog:
        i = C_INNER
        return cls(
            t=rows[:, C_T],
            position=rows[:, C_POS : C_POS + 3],
            velocity=rows[:, C_VEL : C_VEL + 3],
            attitude=rows[:, C_QUAT : C_QUAT + 4],
            rates=rows[:, C_RATE : C_RATE + 3],
            rotor_speed=rows[:, C_ROTOR : C_ROTOR + 4],
            throttle=rows[:, C_THROTTLE : C_THROTTLE + 4],
            wind=rows[:, C_WIND : C_WIND + 3],
            load_position=rows[:, C_LOAD : C_LOAD + 3],
            cable_tension=rows[:, C_TENSION],
            euler=rows[:, i + inner.R_EULER : i + inner.R_EULER + 3],
            euler_ref=rows[:, i + inner.R_EULER_REF : i + inner.R_EULER_REF + 3],
            torque=rows[:, i + inner.R_TORQUE : i + inner.R_TORQUE + 3],
            f_hat_attitude=rows[:, i + inner.R_F_HAT : i + inner.R_F_HAT + 3],
            f_true_attitude=rows[:, i + inner.R_F_TRUE : i + inner.R_F_TRUE + 3],
            saturation=rows[:, i + inner.R_FLAGS],
            thrust_setpoint=rows[:, C_THRUST_SP],
            landed=rows[:, C_LANDED] > 0.5,
            t_outer=outer["t"],
            reference=outer["reference"],
            setpoint=outer["setpoint"],
            f_hat_velocity=outer["f_hat"],
            f_true_velocity=outer["f_true"],
            f_true_velocity_realised=outer["f_true_realised"],
            max_impact_speed=impact,
        )


@dataclass(frozen=True)
class MocapModel:
    """What an outer loop sees in a loopback flight (sim-bridge's NatNet stream read by
    groundctl): poses sampled at ``rate_hz`` with white noise, delivered ``latency`` s
    later, velocity from groundctl's own velocity filter (the lockstep flight's
    :class:`~sim_bridge.lockstep.MocapSampler`). sim-bridge's mocap server takes its
    defaults from here."""

    rate_hz: float = 120.0
    position_noise: float = 0.0003
    """m, standard deviation per axis."""
    attitude_noise_deg: float = 0.1
    latency: float = 0.005
    dropout: float = 0.0
    """Probability that a frame is lost (the loop keeps the last pose it had)."""
    velocity_cutoff_hz: float = 20.0
    seed: int = 0

    def __post_init__(self) -> None:
        for key in ("rate_hz", "velocity_cutoff_hz"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"mocap {key} must be > 0, got {value!r}")
        for key in ("position_noise", "attitude_noise_deg", "latency"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"mocap {key} must be >= 0, got {value!r}")
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout < 1.0):
            raise ConfigError(f"mocap dropout must be in [0, 1), got {self.dropout!r}")


class Simulation:
    """A vehicle on a simulated clock. Drive it with :meth:`advance` (a setpoint for a
    while); a flight with an outer loop goes through the flight core
    (:func:`sim_bridge.lockstep.fly`)."""

    def __init__(self, config: SimulationConfig | None = None, record: bool = True) -> None:
        """``record=False`` keeps only the newest row (a long-running vehicle)."""
        self.config = config or SimulationConfig()
        self.record = record
        self.armed = True
        """Motors enabled; a disarmed vehicle's motors get zero throttle."""
        self.last_row = np.zeros(LOG_COLUMNS)
        cfg = self.config
        self.vehicle = cfg.vehicle
        design = cfg.design_vehicle or cfg.vehicle
        self.model = design.known_model()
        self.dt_inner = 1.0 / cfg.inner.rate_hz
        self.substeps = round(cfg.physics_hz / cfg.inner.rate_hz)
        self.gains = inner_gains(cfg.inner, design)
        self.inner_state = np.zeros(inner.STATE_SIZE)
        self.sensors = SensorSampler(cfg.inner_sensors, cfg.inner.rate_hz, cfg.seed)
        self.time = 0.0
        self.step_index = 0
        self.landed = not cfg.airborne
        self.max_impact = 0.0
        self.efficiency = np.ones(4)
        self.payloads: dict[str, Payload] = dict(cfg.payloads)
        self.wind: list[WindSource] = []
        for source in cfg.wind:
            self._add_wind(source)
        self.events = sorted(cfg.events, key=lambda e: e[0])
        self._work = np.zeros((5, body.STATE_SIZE))
        self.x = np.zeros(body.STATE_SIZE)
        self.airframe = self._build_airframe()
        self._place(np.asarray(cfg.initial_position, dtype=np.float64), cfg.initial_yaw)
        hover = self.vehicle.hover_throttle
        if cfg.airborne:
            self.x[body.ROTOR : body.ROTOR + 4] = self.vehicle.max_rotor_speed * math.sqrt(hover)
        self._pending: list[tuple[float, Setpoint]] = []
        self.setpoint = Setpoint(quat_from_euler(0.0, 0.0, cfg.initial_yaw), 0.0)
        self._rows: list[Vec] = []
        self._wind_rows: tuple[list[UniformSource], Vec, Vec] | None
        self._wind_rows = None
        self.poses = np.empty((0, 7))
        """Per inner step of the last :meth:`advance`: the body origin's NED position
        and its attitude quaternion at the step's end."""

    # -- setup -------------------------------------------------------------------------
    def _add_wind(self, source: WindSource) -> None:
        source = copy.deepcopy(source)
        if isinstance(source, Dryden):
            source = replace(source, seed=source.seed + 7919 * self.config.seed)
        if any(w.name == source.name for w in self.wind):
            raise ConfigError(f"a wind source named {source.name!r} is already active")
        self.wind.append(source)
        self._wind_rows = None

    def _build_airframe(self) -> Airframe:
        rigid = tuple(p for p in self.payloads.values() if isinstance(p, RigidPayload))
        slung = next((p for p in self.payloads.values() if isinstance(p, SlungPayload)), None)
        cfg = self.config
        return airframe(
            self.vehicle, rigid, slung, self.efficiency, cfg.translation_locked, cfg.stand_pivot
        )

    def _place(self, origin: Vec, yaw: float) -> None:
        x = self.x
        x[body.QUAT : body.QUAT + 4] = quat_from_euler(0.0, 0.0, yaw)
        x[body.POS : body.POS + 3] = (
            origin + body._rotation(x[body.QUAT : body.QUAT + 4]) @ self.airframe.cog
        )
        self._hang_load()

    def _hang_load(self) -> None:
        af = self.airframe
        if af.load_mass > 0.0:
            rot = body._rotation(self.x[body.QUAT : body.QUAT + 4])
            anchor = self.x[body.POS : body.POS + 3] + rot @ (af.load_attach - af.cog)
            slung = next(p for p in self.payloads.values() if isinstance(p, SlungPayload))
            right = np.array([rot[0, 1], rot[1, 1], 0.0])  # the body's right, levelled
            right /= max(float(np.linalg.norm(right)), 1e-9)
            a = slung.release_angle
            down = math.sin(a) * right + np.array([0.0, 0.0, math.cos(a)])
            self.x[body.LOAD_POS : body.LOAD_POS + 3] = anchor + af.load_length * down
            self.x[body.LOAD_VEL : body.LOAD_VEL + 3] = self.origin_velocity()

    def _rebuild(self) -> None:
        """New mass properties: keep the body origin's pose and velocity."""
        origin, velocity = self.origin_position(), self.origin_velocity()
        had_load = self.airframe.load_mass > 0.0
        self.airframe = self._build_airframe()
        rot = body._rotation(self.x[body.QUAT : body.QUAT + 4])
        w = self.x[body.RATE : body.RATE + 3]
        cog = self.airframe.cog
        self.x[body.POS : body.POS + 3] = origin + rot @ cog
        self.x[body.VEL : body.VEL + 3] = velocity + rot @ np.cross(w, cog)
        if self.airframe.load_mass > 0.0 and not had_load:
            self._hang_load()

    def apply(self, event: Event) -> None:
        """Apply a disturbance event now (scheduled ones come through here too)."""
        if isinstance(event, AddWind):
            self._add_wind(event.source)
        elif isinstance(event, RemoveWind):
            names = [w.name for w in self.wind]
            if event.name not in names:
                raise ConfigError(f"no active wind source {event.name!r} (active: {names})")
            self.wind = [w for w in self.wind if w.name != event.name]
            self._wind_rows = None
        elif isinstance(event, AttachPayload):
            if event.name in self.payloads:
                raise ConfigError(f"payload {event.name!r} is already attached")
            self.payloads[event.name] = event.payload
            self._rebuild()
        elif isinstance(event, ReleasePayload):
            if event.name not in self.payloads:
                raise ConfigError(f"no payload {event.name!r} attached")
            del self.payloads[event.name]
            self._rebuild()
        else:
            self.efficiency[event.motor - 1] = event.efficiency
            self.airframe = self.airframe._replace(efficiency=self.efficiency.copy())

    def apply_disturbance_param(
        self,
        name: str,
        values: dict[str, float],
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        seed: int = 0,
    ) -> None:
        """Apply the SIM_* disturbance parameter ``name`` given every such value (the
        parameters of ``labspec.px4_params``: sim-bridge's live channel, and the
        lockstep bench's reading of a mission's disturbance schedule). Each kind of
        disturbance is one named source, replaced when its parameters change; the fan
        blows along +x at the point ``SIM_FAN_N/E`` m from ``start``, 0.9 m up, from
        1 m away (the paper's setup)."""
        winds = {w.name for w in self.wind}
        events: list[Event] = []

        def replace_wind(source_name: str, source: WindSource | None) -> None:
            if source_name in winds:
                events.append(RemoveWind(source_name))
            if source is not None:
                events.append(AddWind(source))

        v = values
        if name.startswith("SIM_WIND_"):
            wind = (v["SIM_WIND_N"], v["SIM_WIND_E"], v["SIM_WIND_D"])
            replace_wind("sim-wind", ConstantWind(wind, name="sim-wind") if any(wind) else None)
        elif name == "SIM_TURB_W20":
            w20 = v[name]
            turbulence = Dryden(w20=w20, seed=seed, name="sim-turbulence") if w20 else None
            replace_wind("sim-turbulence", turbulence)
        elif name in ("SIM_FAN_SPD", "SIM_FAN_N", "SIM_FAN_E"):
            target = (start[0] + v["SIM_FAN_N"], start[1] + v["SIM_FAN_E"], -0.9)
            speed = v["SIM_FAN_SPD"]
            fan = FanJet.aimed_at(target, 1.0, (1.0, 0.0, 0.0), speed) if speed else None
            replace_wind("sim-fan", None if fan is None else replace(fan, name="sim-fan"))
        elif name in ("SIM_PLD_MASS", "SIM_PLD_LEN"):
            if "sim-payload" in self.payloads:
                events.append(ReleasePayload("sim-payload"))
            if v["SIM_PLD_MASS"] > 0:
                payload = SlungPayload(v["SIM_PLD_MASS"], v["SIM_PLD_LEN"])
                events.append(AttachPayload("sim-payload", payload))
        elif re.fullmatch(r"SIM_MOT[1-4]_EFF", name):
            events.append(MotorFault(int(name[7]), v[name]))
        else:
            raise ConfigError(f"{name} is not a disturbance parameter")
        for event in events:
            self.apply(event)

    # -- state -------------------------------------------------------------------------
    def origin_position(self) -> Vec:
        return np.asarray(body.origin_at_compiled(self.x, self.airframe.cog))

    def origin_velocity(self) -> Vec:
        return np.asarray(body.origin_velocity_at_compiled(self.x, self.airframe.cog))

    def state(self) -> VehicleState:
        """True body-origin position and velocity (NED) and attitude."""
        return VehicleState(
            self.origin_position(), self.origin_velocity(), self.x[body.QUAT : body.QUAT + 4].copy()
        )

    def held(self, origin: Vec, attitude: Vec, rates: Vec) -> None:
        """A hand holds the vehicle: its origin at ``origin`` (NED), ``attitude``, body
        ``rates``; the body moves with the hand (the origin at rest)."""
        x = self.x
        x[body.QUAT : body.QUAT + 4] = attitude
        x[body.RATE : body.RATE + 3] = rates
        rot = body._rotation(attitude)
        cog = self.airframe.cog
        x[body.POS : body.POS + 3] = origin + rot @ cog
        x[body.VEL : body.VEL + 3] = rot @ np.cross(rates, cog)

    def set_load(self, position: Vec, velocity: Vec | None = None) -> None:
        """Place the slung load (NED, m) — e.g. to start a swing; it must be within the
        cable's reach of the attach point."""
        af = self.airframe
        if af.load_mass <= 0.0:
            raise ConfigError("no slung payload is attached")
        rot = body._rotation(self.x[body.QUAT : body.QUAT + 4])
        anchor = self.x[body.POS : body.POS + 3] + rot @ (af.load_attach - af.cog)
        if np.linalg.norm(np.asarray(position) - anchor) > af.load_length * (1 + 1e-9):
            raise ConfigError(f"load position is beyond the {af.load_length} m cable")
        self.x[body.LOAD_POS : body.LOAD_POS + 3] = position
        self.x[body.LOAD_VEL : body.LOAD_VEL + 3] = 0.0 if velocity is None else velocity

    # -- running -----------------------------------------------------------------------
    def send(self, setpoint: Setpoint) -> None:
        """Hand a setpoint to the vehicle; it arrives after the transport delay."""
        self._pending.append((self.time + self.config.transport_delay, setpoint))

    def _wind_arrays(self, n_physics: int) -> tuple[Vec, Vec, Vec]:
        """The uniform wind per physics step, and the fans' and tunnels' rows (kept
        between calls while the sources stay the same)."""
        if self._wind_rows is None:
            fans = [s.row() for s in self.wind if isinstance(s, FanJet)]
            tunnels = [s.row() for s in self.wind if isinstance(s, WindTunnel)]
            uniform_sources: list[UniformSource] = [
                s for s in self.wind if not isinstance(s, FanJet | WindTunnel)
            ]
            rows = (uniform_sources, np.array(fans).reshape(-1, FAN_COLUMNS),
                    np.array(tunnels).reshape(-1, TUNNEL_COLUMNS))  # fmt: skip
            self._wind_rows = rows
        sources, fan_rows, tunnel_rows = self._wind_rows
        uniform = np.zeros((n_physics, 3))
        if sources:
            dt = self.dt_inner / self.substeps
            times: Vec = self.time + dt * np.arange(n_physics, dtype=np.float64)
            for source in sources:
                uniform += source.sample(times)
        return uniform, fan_rows, tunnel_rows

    def _run_inner_steps(self, count: int, poses: Vec) -> None:
        uniform, fans, tunnels = self._wind_arrays(count * self.substeps)
        rows = np.empty((count, LOG_COLUMNS))
        sp = self.setpoint
        rates = (
            np.zeros(3) if sp.body_rates is None else np.asarray(sp.body_rates, dtype=np.float64)
        )
        self.landed, impact = _advance_vehicle(
            self.gains, self.inner_state, self.x, self.airframe, fans, tunnels, uniform,
            np.asarray(sp.attitude, dtype=np.float64), float(sp.thrust), rates,
            self.time, self.dt_inner, self.substeps, self.landed, self.armed,
            self.sensors.history, self.sensors.head, self.sensors.noise(count), rows, poses,
            self._work,
        )  # fmt: skip
        self.max_impact = max(self.max_impact, impact)
        self.last_row = rows[-1]
        if self.record:
            self._rows.append(rows)
        self.step_index += count
        self.time = self.step_index * self.dt_inner

    def advance(self, duration: float) -> None:
        """Run for ``duration`` s (rounded to inner steps), applying pending setpoints
        and scheduled events at their inner step; :attr:`poses` holds the body origin's
        position and attitude at the end of each of these steps."""
        begin = self.step_index
        end = self.step_index + round(duration / self.dt_inner)
        self.poses = np.empty((end - begin, 7))
        while self.step_index < end:
            while self.events and self._step_of(self.events[0][0]) <= self.step_index:
                self.apply(self.events.pop(0)[1])
            while self._pending and self._step_of(self._pending[0][0]) <= self.step_index:
                self.setpoint = self._pending.pop(0)[1]
            stop = end
            if self.events:
                stop = min(stop, max(self._step_of(self.events[0][0]), self.step_index + 1))
            if self._pending:
                stop = min(stop, max(self._step_of(self._pending[0][0]), self.step_index + 1))
            self._run_inner_steps(
                stop - self.step_index, self.poses[self.step_index - begin : stop - begin]
            )

    def _step_of(self, t: float) -> int:
        return math.ceil(t / self.dt_inner - 1e-9)

    def log(self, outer: dict[str, Vec] | None = None) -> SimulationLog:
        rows = np.concatenate(self._rows) if self._rows else np.empty((0, LOG_COLUMNS))
        empty = {
            "t": np.empty(0),
            "reference": np.empty((0, 3)),
            "setpoint": np.empty((0, 4)),
            "f_hat": np.empty((0, 3)),
            "f_true": np.empty((0, 3)),
            "f_true_realised": np.empty((0, 3)),
        }
        return SimulationLog.from_rows(rows, outer or empty, self.max_impact)

    def hold(self, duration: float, setpoint: Setpoint) -> SimulationLog:
        """Fly ``setpoint`` for ``duration`` s; the log of the whole run so far."""
        self.send(setpoint)
        self.advance(duration)
        return self.log()


def hover_setpoint(vehicle: Vehicle, yaw: float = 0.0) -> Setpoint:
    """Level attitude at the bare vehicle's hover thrust ``m g / T_max``."""
    return Setpoint(quat_from_euler(0.0, 0.0, yaw), vehicle.mass * G / vehicle.max_thrust)
