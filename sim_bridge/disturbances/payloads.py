"""Payloads: rigid offset masses (move the CoG and inertia) and a slung load on an
inextensible massless cable (a spherical pendulum that can go slack)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundctl.control.types import ConfigError, Vec
from labspec.vehicle import ROTOR_SPIN, Vehicle
from sim_bridge.dynamics.quadrotor import Airframe

Triple = tuple[float, float, float]


def _finite3(name: str, values: Triple) -> None:
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{name} must be 3 finite numbers (FRD, m), got {values!r}")


@dataclass(frozen=True)
class RigidPayload:
    """A point mass fixed to the body at ``position`` (FRD, m, from the body origin)."""

    mass: float
    position: Triple

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0.0):
            raise ConfigError(f"payload mass must be > 0 kg, got {self.mass!r}")
        _finite3("payload position", self.position)


@dataclass(frozen=True)
class SlungPayload:
    """A point mass on a cable of ``length`` hung from ``attach`` (FRD, m, from the body
    origin); ``drag`` is a linear air drag on the load, N/(m/s)."""

    mass: float
    length: float
    attach: Triple = (0.0, 0.0, 0.0)
    drag: float = 0.0
    release_angle: float = 0.0
    """rad off the vertical, towards the body's right (+y), where the load is let go
    when it is hung: 0 hangs it still; otherwise it swings at √(g/L)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0.0):
            raise ConfigError(f"slung payload mass must be > 0 kg, got {self.mass!r}")
        if not (math.isfinite(self.release_angle) and abs(self.release_angle) < math.pi / 2):
            raise ConfigError(
                f"slung payload release angle must be within ±90°, got {self.release_angle!r}"
            )
        if not (math.isfinite(self.length) and self.length > 0.0):
            raise ConfigError(f"slung payload cable length must be > 0 m, got {self.length!r}")
        if not (math.isfinite(self.drag) and self.drag >= 0.0):
            raise ConfigError(f"slung payload drag must be >= 0, got {self.drag!r}")
        _finite3("slung payload attach point", self.attach)


def midpoint_of_motors_1_4(vehicle: Vehicle) -> Triple:
    """The paper's payload point: halfway between motors 1 (front-right) and 4
    (rear-right), i.e. on the right side at ``y = l/√2``."""
    return (0.0, vehicle.arm_length / math.sqrt(2), 0.0)


def airframe(
    vehicle: Vehicle,
    rigid: tuple[RigidPayload, ...] = (),
    slung: SlungPayload | None = None,
    efficiency: Vec | None = None,
    translation_locked: bool = False,
    pivot: Triple | None = None,
) -> Airframe:
    """The kernels' view of ``vehicle`` with its payloads: total rigid mass, CoG and the
    inertia about it (parallel-axis theorem), and the motor efficiencies (1 = healthy).
    On a stand whose ``pivot`` (FRD, m, from the body origin) is not the CoG, the kernels'
    point is the pivot and the inertia is about it."""
    masses = [vehicle.mass] + [p.mass for p in rigid]
    points = [np.zeros(3)] + [np.array(p.position, dtype=np.float64) for p in rigid]
    total = float(sum(masses))
    cog: Vec = np.sum([m * r for m, r in zip(masses, points, strict=True)], axis=0) / total
    inertia = np.diag(np.array(vehicle.inertia, dtype=np.float64))
    inertia = inertia + vehicle.mass * (cog @ cog * np.eye(3) - np.outer(cog, cog))
    for p, r in zip(rigid, points[1:], strict=True):
        d = r - cog
        inertia = inertia + p.mass * (d @ d * np.eye(3) - np.outer(d, d))
    gravity_arm = np.zeros(3)
    if pivot is not None:
        if not translation_locked:
            raise ConfigError("a stand pivot needs the vehicle on the stand (translation locked)")
        _finite3("stand pivot", pivot)
        gravity_arm = cog - np.array(pivot, dtype=np.float64)
        d = gravity_arm
        inertia = inertia + total * (d @ d * np.eye(3) - np.outer(d, d))
        cog = np.array(pivot, dtype=np.float64)
    eff = np.ones(4) if efficiency is None else np.array(efficiency, dtype=np.float64)
    if eff.shape != (4,) or np.any(~np.isfinite(eff)) or np.any(eff < 0) or np.any(eff > 1):
        raise ConfigError(f"motor efficiencies must be 4 values in [0, 1], got {eff.tolist()}")
    return Airframe(
        mass=total,
        inertia=np.ascontiguousarray(inertia),
        inertia_inv=np.ascontiguousarray(np.linalg.inv(inertia)),
        cog=np.asarray(cog, dtype=np.float64),
        rotors=np.ascontiguousarray(vehicle.rotor_positions()),
        spin=ROTOR_SPIN.copy(),
        k_f=vehicle.thrust_coefficient,
        k_m=vehicle.moment_coefficient,
        omega_max=vehicle.max_rotor_speed,
        tau_up=vehicle.motor_time_constant_up,
        tau_down=vehicle.motor_time_constant_down,
        rotor_inertia=vehicle.rotor_inertia,
        rotor_drag=vehicle.rotor_drag_coefficient,
        rolling_moment=vehicle.rolling_moment_coefficient,
        body_drag=np.array(vehicle.body_drag, dtype=np.float64),
        linear_drag=vehicle.linear_drag,
        angular_damping=vehicle.angular_damping,
        efficiency=eff,
        load_mass=0.0 if slung is None else slung.mass,
        load_length=1.0 if slung is None else slung.length,
        load_attach=np.zeros(3) if slung is None else np.array(slung.attach, dtype=np.float64),
        load_drag=0.0 if slung is None else slung.drag,
        translation_locked=translation_locked,
        gravity_arm=gravity_arm,
    )
