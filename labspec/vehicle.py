"""Vehicle descriptions: the paper's two airframes (Table 1) and any other from TOML.

An X quadrotor in FRD with PX4's motor order: 1 front-right and 2 rear-left spin
counter-clockwise seen from above, 3 front-left and 4 rear-right clockwise. Motors are
first order in speed with separate up/down time constants, thrust ``k_f ω²`` and yaw
moment ``k_m ω²`` (DESIGN 5.1).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control.types import ConfigError, G, KnownModel, Vec

ROTOR_SPIN = np.array([-1.0, -1.0, 1.0, 1.0])
"""Spin of each rotor about body +z (down): −1 is counter-clockwise seen from above."""

ROTOR_DIRECTIONS = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]]) / math.sqrt(2)
"""Unit (x, y) of each arm in FRD: front-right, rear-left, front-left, rear-right."""


@dataclass(frozen=True)
class Vehicle:
    """Rigid-body, rotor and drag parameters, SI units, body frame FRD."""

    name: str
    mass: float
    """kg, without payloads."""
    inertia: tuple[float, float, float]
    """Principal moments ``(I_x, I_y, I_z)`` about the centre of gravity, kg·m²."""
    arm_length: float
    """Centre to rotor hub, m (the paper's ``l``)."""
    thrust_coefficient: float
    """``k_f``: rotor thrust ``k_f ω²`` in N per (rad/s)²."""
    moment_coefficient: float
    """``k_m``: rotor drag moment ``k_m ω²`` in N·m per (rad/s)²."""
    max_rotor_speed: float
    """rad/s at full throttle."""
    motor_time_constant_up: float = 0.0125
    """s, spinning up (PX4 Gazebo x500)."""
    motor_time_constant_down: float = 0.025
    """s, spinning down."""
    rotor_inertia: float = 6.0e-5
    """kg·m² of one rotor with its motor bell (gyroscopic terms)."""
    rotor_drag_coefficient: float = 8.06428e-5
    """H-force ``−k ω v_⊥`` per rotor, N per (rad/s · m/s) (x500's rotorDragCoefficient)."""
    rolling_moment_coefficient: float = 1.0e-6
    """``μ₁``: the moment ``−|ω| μ₁ v_⊥`` of a rotor in edgewise flow (its advancing blade
    lifting more than its retreating one), N·m per (rad/s · m/s), as PX4's Gazebo models
    it (gz-sim MulticopterMotorModel, after Martin & Salaün 2010; x500's
    rollingMomentCoefficient): one sign for every spin direction, so it adds over the four."""
    body_drag: tuple[float, float, float] = (0.03, 0.03, 0.06)
    """Quadratic parasitic drag ``−|v_a| diag(c) v_a`` in body axes, N/(m/s)²."""
    linear_drag: float = 0.0
    """Linear drag ``−k v_a`` on the air-relative velocity, N/(m/s) (PX4 SIH: SIH_KDV)."""
    angular_damping: float = 0.0
    """Linear angular damper ``−k ω``, N·m/(rad/s) (PX4 SIH: SIH_KDW)."""
    rotor_height: float = 0.0
    """m, the rotor hubs above the body origin (the CoG of the bare airframe): the moment
    arm of the H-forces (negative: below, as on a pusher layout)."""

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("vehicle name must not be empty")
        if not (isinstance(self.rotor_height, int | float) and math.isfinite(self.rotor_height)):
            raise ConfigError(f"vehicle rotor_height must be a finite number, got "
                              f"{self.rotor_height!r}")  # fmt: skip
        for f in fields(self):
            if f.name in ("name", "rotor_height"):
                continue
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if f.name in ("inertia", "body_drag") and len(values) != 3:
                raise ConfigError(f"vehicle {f.name} needs 3 values (x, y, z), got {len(values)}")
            for v in values:
                if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                    raise ConfigError(f"vehicle {f.name} must be a finite number, got {v!r}")
                allow_zero = f.name in ("rotor_drag_coefficient", "body_drag", "rotor_inertia",
                                        "linear_drag", "angular_damping",
                                        "rolling_moment_coefficient")  # fmt: skip
                if v < 0.0 or (v == 0.0 and not allow_zero):
                    bound = ">= 0" if allow_zero else "> 0"
                    raise ConfigError(f"vehicle {f.name} must be {bound}, got {v!r}")
        if self.hover_throttle >= 0.9:
            raise ConfigError(
                f"vehicle {self.name!r} cannot hover: mass {self.mass} kg needs "
                f"{self.hover_throttle:.0%} of its {self.max_thrust:.1f} N maximum thrust"
            )

    @property
    def motor_max_thrust(self) -> float:
        """N, one rotor at full throttle."""
        return self.thrust_coefficient * self.max_rotor_speed**2

    @property
    def max_thrust(self) -> float:
        """N, all four rotors at full throttle (``T_max`` of DESIGN 3.2.6)."""
        return 4.0 * self.motor_max_thrust

    @property
    def hover_throttle(self) -> float:
        """Normalised thrust ``m g / T_max`` that hovers the bare vehicle."""
        return self.mass * G / self.max_thrust

    @property
    def yaw_moment_ratio(self) -> float:
        """``κ = k_m / k_f``, m: yaw moment per newton of rotor thrust."""
        return self.moment_coefficient / self.thrust_coefficient

    def with_errors(
        self,
        mass: float = 0.0,
        inertia: float = 0.0,
        thrust: float = 0.0,
        motor_tau: float = 0.0,
    ) -> Vehicle:
        """This vehicle built differently from its description: each argument a
        fraction (``0.1``: 10 % more) of the mass, the three moments of inertia, the
        thrust coefficient ``k_f`` and both motor time constants. What a controller that
        keeps this (nominal) description meets as model error."""
        for label, value in (("mass", mass), ("inertia", inertia), ("thrust", thrust),
                             ("motor_tau", motor_tau)):  # fmt: skip
            if not (math.isfinite(value) and -0.9 <= value <= 9.0):
                raise ConfigError(f"{label} error must be a fraction in [-0.9, 9], got {value!r}")
        return replace(
            self,
            mass=self.mass * (1 + mass),
            inertia=tuple(i * (1 + inertia) for i in self.inertia),  # type: ignore[arg-type]
            thrust_coefficient=self.thrust_coefficient * (1 + thrust),
            motor_time_constant_up=self.motor_time_constant_up * (1 + motor_tau),
            motor_time_constant_down=self.motor_time_constant_down * (1 + motor_tau),
        )

    def rotor_positions(self) -> Vec:
        """Hub positions (4 × 3, m) in FRD relative to the body origin."""
        xy = ROTOR_DIRECTIONS * self.arm_length
        return np.column_stack([xy, np.full(4, -self.rotor_height)])

    def known_model(self) -> KnownModel:
        """What groundctl's outer loop is told about this vehicle."""
        return KnownModel(mass=self.mass, max_thrust=self.max_thrust)

    def exact_power_coefficients(self) -> tuple[float, float, float, float]:
        """Eq. (5) coefficients that make each mixer channel physically exact:
        ``ε_T = 1/(4 T_m)``, ``ε_τx = ε_τy = 1/(4 a T_m)`` with ``a = l/√2``,
        ``ε_τz = 1/(4 κ T_m)``. For the standard vehicle these are Table 4's CFO column."""
        tm = self.motor_max_thrust
        a = self.arm_length / math.sqrt(2)
        return (
            1 / (4 * tm),
            1 / (4 * a * tm),
            1 / (4 * a * tm),
            1 / (4 * self.yaw_moment_ratio * tm),
        )


def _standard() -> Vehicle:
    # Table 4's CFO power coefficients are exact for this airframe when one motor gives
    # 1/(4·0.026) = 9.615 N (hover at 54 %) and κ = 1/(4·9.615·1.229) = 0.02116 m.
    motor_thrust = 1.0 / (4 * 0.026)
    omega_max = 1000.0
    k_f = motor_thrust / omega_max**2
    return Vehicle(
        name="standard",
        mass=2.125,
        inertia=(0.02145, 0.02145, 0.03223),
        arm_length=0.225,
        thrust_coefficient=k_f,
        moment_coefficient=k_f / (4 * motor_thrust * 1.229),
        max_rotor_speed=omega_max,
    )


def _wind_tunnel() -> Vehicle:
    # A 1.07 kg, 0.2 m-diagonal-arm frame on 5-inch props: 21 N total, hover at 50 %.
    motor_thrust = 1.072 * G / 0.5 / 4
    omega_max = 2200.0
    k_f = motor_thrust / omega_max**2
    return Vehicle(
        name="wind-tunnel",
        mass=1.072,
        inertia=(0.0039, 0.0039, 0.0059),
        arm_length=0.1,
        thrust_coefficient=k_f,
        moment_coefficient=0.0125 * k_f,
        max_rotor_speed=omega_max,
        motor_time_constant_up=0.01,
        motor_time_constant_down=0.02,
        rotor_inertia=8.0e-6,
        rotor_drag_coefficient=3.0e-5,
        # x500's published μ₁ unscaled: the only measured value we have; 5-inch props
        # would give less, so this is if anything an upper estimate of the moment
        rolling_moment_coefficient=1.0e-6,
        body_drag=(0.015, 0.015, 0.03),
        rotor_height=0.02,  # motor bells on the arms, props above: 2 cm over the CoG
    )


def _px4_sih() -> Vehicle:
    # PX4 SITL's SIH quadrotor X (src/modules/simulation/simulator_sih, defaults): 1 kg,
    # SIH_T_MAX 5 N and SIH_Q_MAX 0.1 N·m per rotor, moment arm SIH_L_ROLL = L_PITCH
    # 0.2 m (a 0.283 m arm at 45°), SIH_T_TAU 0.05 s both ways, SIH_KDV 1 N/(m/s),
    # SIH_KDW 0.025 N·m/(rad/s). SIH's thrust is linear in the command, as here; it has
    # no rotor inertia, H-force, rolling moment or quadratic drag.
    motor_thrust, omega_max = 5.0, 1000.0
    k_f = motor_thrust / omega_max**2
    return Vehicle(
        name="px4-sih",
        mass=1.0,
        inertia=(0.025, 0.025, 0.030),
        arm_length=0.2 * math.sqrt(2.0),
        thrust_coefficient=k_f,
        moment_coefficient=k_f * 0.1 / motor_thrust,
        max_rotor_speed=omega_max,
        motor_time_constant_up=0.05,
        motor_time_constant_down=0.05,
        rotor_inertia=0.0,
        rotor_drag_coefficient=0.0,
        rolling_moment_coefficient=0.0,
        body_drag=(0.0, 0.0, 0.0),
        linear_drag=1.0,
        angular_damping=0.025,
    )


PRESETS: dict[str, Vehicle] = {v.name: v for v in (_standard(), _wind_tunnel(), _px4_sih())}
"""The paper's Table 1 airframes, and PX4 SITL's SIH quadrotor, by name."""


def vehicle_from_mapping(data: dict[str, Any], source: str) -> Vehicle:
    """A validated vehicle from a TOML-like table; ``source`` names it in errors."""
    known = {f.name for f in fields(Vehicle)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown vehicle field(s) {unknown}; known: {sorted(known)}")
    missing = sorted(
        f.name
        for f in fields(Vehicle)
        if f.name not in data and f.default is MISSING and f.default_factory is MISSING
    )
    if missing:
        raise ConfigError(f"{source}: missing vehicle field(s) {missing}")
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return Vehicle(**values)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    except TypeError as err:
        raise ConfigError(f"{source}: {err}") from None


def load_vehicle(name_or_path: str) -> Vehicle:
    """A preset by name (``standard``, ``wind-tunnel``) or a vehicle TOML file.

    The file holds the :class:`Vehicle` fields at top level or under ``[vehicle]``.
    """
    if name_or_path in PRESETS:
        return PRESETS[name_or_path]
    path = Path(name_or_path)
    if not path.is_file():
        raise ConfigError(
            f"vehicle {name_or_path!r} is neither a preset ({', '.join(PRESETS)}) nor a file"
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    table = data.get("vehicle", data)
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [vehicle] must be a table")
    table.setdefault("name", path.stem)
    return vehicle_from_mapping(table, str(path))
