"""Typed data that crosses the control library's boundary (DESIGN Sec. 2, 8).

Frames: world NED, body FRD, SI units, quaternions ``[w, x, y, z]`` (body FRD → NED),
Euler angles ZYX (yaw ψ, pitch θ, roll φ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal, TypeVar

import numpy as np
import numpy.typing as npt

Vec = npt.NDArray[np.float64]

Num = TypeVar("Num", float, Vec)
"""A kernel argument: a float (numba loops) or a float64 array (numpy callers)."""

G = 9.80665
"""Standard gravity (m/s²)."""


class ConfigError(ValueError):
    """A controller, observer or differentiator configuration that cannot be run."""


def vec3(values: npt.ArrayLike, name: str) -> Vec:
    """A finite float64 3-vector, or a ConfigError naming ``name``."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ConfigError(f"{name} must have 3 components (x, y, z), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def state_like(value: npt.ArrayLike, shape: tuple[int, ...]) -> Vec:
    """A fresh float64 state array holding ``value``, shaped as ``value`` and ``shape``
    broadcast together (scalar gains serve any number of axes)."""
    arr = np.asarray(value, dtype=np.float64)
    return np.array(np.broadcast_to(arr, np.broadcast_shapes(shape, arr.shape)))


def require_positive(name: str, values: npt.ArrayLike) -> None:
    """Raise ConfigError unless every value is finite and > 0."""
    arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    if np.any(arr <= 0.0):
        raise ConfigError(f"{name} must be > 0, got {arr.tolist()}")


def require_dt(dt: float) -> None:
    """Raise ConfigError unless ``dt`` is a finite positive step in seconds."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ConfigError(f"dt must be a finite step > 0 s, got {dt!r}")


@dataclass(frozen=True)
class KnownModel:
    """What the outer loop knows of the vehicle: mass and total maximum thrust.

    ``max_thrust`` (N, all rotors) maps thrust to PX4's normalised thrust, ``U / T_max``
    (DESIGN 3.2.6); hover thrust is ``m g / T_max``.
    """

    mass: float
    max_thrust: float
    gravity: float = G

    def __post_init__(self) -> None:
        require_positive("mass", self.mass)
        require_positive("max_thrust", self.max_thrust)
        require_positive("gravity", self.gravity)
        if self.hover_thrust >= 1.0:
            raise ConfigError(
                f"max_thrust {self.max_thrust} N cannot lift mass {self.mass} kg "
                f"(hover thrust would be {self.hover_thrust:.2f} of maximum)"
            )

    @property
    def hover_thrust(self) -> float:
        """Normalised thrust that balances gravity."""
        return self.mass * self.gravity / self.max_thrust

    @property
    def input_gain(self) -> Vec:
        """``b_i`` of the velocity loop, eq. (6): ``b_x = b_y = −g``, ``b_z = −1/m``."""
        return np.array([-self.gravity, -self.gravity, -1.0 / self.mass])

    @property
    def known_accel(self) -> Vec:
        """``f_ik`` of eq. (6): gravity along NED z."""
        return np.array([0.0, 0.0, self.gravity])


@dataclass(frozen=True)
class OutputLimits:
    """Limits every outer-loop controller respects; defaults are PX4's
    (MPC_TILTMAX_AIR 45°, MPC_THR_MIN 0.12, MPC_THR_MAX 1.0)."""

    max_tilt: float = math.radians(45.0)
    thrust_min: float = 0.12
    thrust_max: float = 1.0

    def __post_init__(self) -> None:
        if not (0.0 < self.max_tilt < math.pi / 2):
            raise ConfigError(f"max_tilt must be in (0, π/2) rad, got {self.max_tilt!r}")
        if not (0.0 <= self.thrust_min < self.thrust_max <= 1.0):
            raise ConfigError(
                "thrust limits need 0 <= thrust_min < thrust_max <= 1, got "
                f"thrust_min={self.thrust_min!r}, thrust_max={self.thrust_max!r}"
            )


@dataclass(frozen=True)
class VehicleState:
    """Estimated translational state in NED and attitude (quaternion body FRD → NED).

    ``vehicle_attitude`` is the autopilot's own attitude estimate (PX4's
    ATTITUDE_QUATERNION), the one its attitude loop regulates: the realised observer
    input is computed on it when known, so that a gap between the autopilot's estimate
    and the mocap's truth is a disturbance the observer sees, not an unobserved error.
    """

    position: Vec
    velocity: Vec
    attitude: Vec = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    vehicle_attitude: Vec | None = None

    @property
    def regulated_attitude(self) -> Vec:
        """The attitude the vehicle's attitude loop tracks: its own estimate if known."""
        return self.attitude if self.vehicle_attitude is None else self.vehicle_attitude


@dataclass(frozen=True)
class Reference:
    """Trajectory reference in NED: position, its first two derivatives, and yaw (rad)."""

    position: Vec
    velocity: Vec = field(default_factory=lambda: np.zeros(3))
    acceleration: Vec = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0


@dataclass(frozen=True)
class AttitudeThrustSetpoint:
    """What goes to PX4 as SET_ATTITUDE_TARGET: ZYX Euler angles (rad) and normalised
    thrust in [0, 1], with which output clamps were active on this tick."""

    roll: float
    pitch: float
    yaw: float
    thrust: float
    tilt_limited: bool = False
    thrust_limited: bool = False

    kind: Literal["attitude"] = field(default="attitude", init=False, repr=False)
    """How the vehicle takes it: SET_ATTITUDE_TARGET, flown by its attitude loop."""

    def attitude_thrust(self) -> tuple[float, float, float, float]:
        """Roll, pitch, yaw (rad) and normalised thrust, as logged."""
        return self.roll, self.pitch, self.yaw, self.thrust

    def perturbed(self, d_roll: float, d_pitch: float, d_thrust: float) -> AttitudeThrustSetpoint:
        """This setpoint with an excitation added (``groundctl identify``), thrust kept
        in [0, 1]."""
        thrust = min(max(self.thrust + d_thrust, 0.0), 1.0)
        return replace(self, roll=self.roll + d_roll, pitch=self.pitch + d_pitch, thrust=thrust)


@dataclass(frozen=True)
class PositionVelocitySetpoint:
    """What goes to PX4 as SET_POSITION_TARGET_LOCAL_NED: position (NED m), velocity
    (NED m/s), acceleration (NED m/s², PX4's feed-forward) and yaw (rad), flown by the
    autopilot's own position controller."""

    position: Vec
    velocity: Vec
    yaw: float
    acceleration: Vec = field(default_factory=lambda: np.zeros(3))
    tilt_limited: bool = False
    thrust_limited: bool = False
    kind: Literal["position"] = field(default="position", init=False, repr=False)
    """How the vehicle takes it: flown by its own position controller."""

    def attitude_thrust(self) -> tuple[float, float, float, float]:
        """No attitude or thrust of groundctl's: NaN, as logged."""
        return math.nan, math.nan, self.yaw, math.nan

    def perturbed(self, d_roll: float, d_pitch: float, d_thrust: float) -> PositionVelocitySetpoint:
        """An attitude excitation has nothing to act on here."""
        raise ConfigError("an excitation needs attitude setpoints, not the autopilot's own")


Setpoint = AttitudeThrustSetpoint | PositionVelocitySetpoint
"""A setpoint of either kind: its ``kind`` says which the vehicle is sent."""


@dataclass(frozen=True)
class OuterLoopInternals:
    """Per-tick internals for logging, all NED, per axis (x, y, z).

    ``f_hat`` estimates the unknown lumped acceleration ``f_iu`` of eq. (6) (m/s²),
    NaN for controllers without a disturbance estimate; ``accel_command`` is the
    acceleration the controller's feedback law asks for, before disturbance compensation
    and output clamps; ``velocity_ref`` / ``velocity_ref_rate`` are ``v'_d`` and its
    differentiated rate (eq. 9, 38), or the controller's equivalent (NaN where none).
    """

    f_hat: Vec
    accel_command: Vec
    velocity_ref: Vec
    velocity_ref_rate: Vec


@dataclass(frozen=True)
class OuterLoopOutput:
    """One outer-loop tick: the setpoint to send and the internals to log."""

    setpoint: Setpoint
    internals: OuterLoopInternals
