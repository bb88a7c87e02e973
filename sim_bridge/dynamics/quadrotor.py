"""6-DOF X-quadrotor dynamics as numba kernels (DESIGN 5.1).

State (world NED, body FRD), at the centre of gravity ``c`` of the rigid assembly:
``p (3), v (3), q (4, body → world), ω (3, body), rotor speeds (4)``, then a slung
load's position and velocity (6, world). Forces act at the CoG; rotor hubs, the cable
attach point and the body origin (what mocap tracks) are body-frame offsets from it.
On a stand (``translation_locked``) the state's point is the stand's pivot instead,
fixed, the vehicle turning about it with the inertia about it; the weight and the body
drag act at the CoG, ``gravity_arm`` from the pivot, and make moments.

Per step, with the wind ``w`` held: thrust ``k_f η ω_i²`` along −z_b at each hub, the
rotor H-force ``−k_rd ω_i v_⊥`` on each hub's air-relative velocity and its rolling
moment ``−μ₁ ω_i v_⊥`` (PX4 Gazebo's MulticopterMotorModel), quadratic body
drag ``−|v_a| diag(c) v_a`` and linear drag ``−k_v v_a``, a linear angular damper
``−k_w ω`` (PX4 SIH's KDV, KDW), yaw moments ``∓k_m η ω_i²``, rotor gyroscopics, and the
cable tension of an inextensible massless cable (zero when slack, never pushing).
RK4 integrates; after each step the cable constraint is projected (an inelastic jerk
when it snaps taut) and ground contact is resolved (a landed state, no bounce).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from groundctl.control.jit import compiled
from groundctl.control.rotations import euler_from_quat, rotation_from_quat
from groundctl.control.types import G, Vec

POS, VEL, QUAT, RATE, ROTOR, LOAD_POS, LOAD_VEL = 0, 3, 6, 10, 13, 17, 20
STATE_SIZE = 23

_rotation = compiled(rotation_from_quat)
_euler = compiled(euler_from_quat)

CABLE_STIFFNESS = 400.0
"""Baumgarte ω² (1/s²) pulling the cable length back to ``L`` between projections."""
CABLE_DAMPING = 40.0
"""Baumgarte 2ζω (1/s)."""


class Airframe(NamedTuple):
    """Everything the kernels need, as numba-friendly fields (see :func:`airframe`)."""

    mass: float
    inertia: Vec
    inertia_inv: Vec
    cog: Vec
    rotors: Vec
    spin: Vec
    k_f: float
    k_m: float
    omega_max: float
    tau_up: float
    tau_down: float
    rotor_inertia: float
    rotor_drag: float
    rolling_moment: float
    body_drag: Vec
    linear_drag: float
    angular_damping: float
    efficiency: Vec
    load_mass: float
    load_length: float
    load_attach: Vec
    load_drag: float
    translation_locked: bool
    gravity_arm: Vec
    """Body-frame CoG from the state's point: zero in flight, CoG − pivot on a stand."""


def _mv(m: Vec, v: Vec) -> Vec:
    """``m v`` for 3 × 3 ``m`` (numba's ``@`` needs SciPy's BLAS)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]
    return out


def _mtv(m: Vec, v: Vec) -> Vec:
    """``mᵀ v`` for 3 × 3 ``m``."""
    out = np.empty(3)
    for i in range(3):
        out[i] = m[0, i] * v[0] + m[1, i] * v[1] + m[2, i] * v[2]
    return out


def _dot(a: Vec, b: Vec) -> float:
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


_mv_c, _mtv_c, _dot_c = compiled(_mv), compiled(_mtv), compiled(_dot)


def _cross(a: Vec, b: Vec) -> Vec:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


_cross_c = compiled(_cross)


def derivative(x: Vec, throttle: Vec, wind: Vec, af: Airframe, rot: Vec, out: Vec) -> float:
    """Write ``ẋ`` into ``out`` for motor throttles in [0, 1] (thrust-linear), the wind
    (world) and ``rot = R(q)``; return the cable tension (N). Scalar arithmetic: this is
    the simulator's hot loop."""
    vx, vy, vz = x[VEL] - wind[0], x[VEL + 1] - wind[1], x[VEL + 2] - wind[2]
    # air-relative velocity in body axes, v_b = Rᵀ v_a
    ax = rot[0, 0] * vx + rot[1, 0] * vy + rot[2, 0] * vz
    ay = rot[0, 1] * vx + rot[1, 1] * vy + rot[2, 1] * vz
    az = rot[0, 2] * vx + rot[1, 2] * vy + rot[2, 2] * vz
    p, q, r = x[RATE], x[RATE + 1], x[RATE + 2]
    fx = fy = fz = 0.0
    tx = ty = tz = 0.0
    spin_sum = spin_rate_sum = 0.0
    for i in range(4):
        omega = x[ROTOR + i]
        cmd = af.omega_max * math.sqrt(min(max(throttle[i], 0.0), 1.0))
        rate = (cmd - omega) / (af.tau_up if cmd > omega else af.tau_down)
        out[ROTOR + i] = rate
        thrust = af.k_f * af.efficiency[i] * omega * omega
        lx = af.rotors[i, 0] - af.cog[0]
        ly = af.rotors[i, 1] - af.cog[1]
        lz = af.rotors[i, 2] - af.cog[2]
        # hub air velocity v_b + ω × l; H-force on its part in the rotor plane
        hx = ax + q * lz - r * ly
        hy = ay + r * lx - p * lz
        f0 = -af.rotor_drag * omega * hx
        f1 = -af.rotor_drag * omega * hy
        f2 = -thrust
        fx += f0
        fy += f1
        fz += f2
        tx += ly * f2 - lz * f1 - af.rolling_moment * omega * hx
        ty += lz * f0 - lx * f2 - af.rolling_moment * omega * hy
        tz += lx * f1 - ly * f0 - af.spin[i] * af.k_m * af.efficiency[i] * omega * omega
        spin_sum += af.spin[i] * omega
        spin_rate_sum += af.spin[i] * rate
    speed = math.sqrt(ax * ax + ay * ay + az * az)
    dx = -(speed * af.body_drag[0] + af.linear_drag) * ax
    dy = -(speed * af.body_drag[1] + af.linear_drag) * ay
    dz = -(speed * af.body_drag[2] + af.linear_drag) * az
    fx += dx
    fy += dy
    fz += dz
    if af.translation_locked:  # weight (Rᵀ m g e_z) and body drag at the CoG, about the pivot
        ga = af.gravity_arm
        gx = dx + rot[2, 0] * af.mass * G
        gy = dy + rot[2, 1] * af.mass * G
        gz = dz + rot[2, 2] * af.mass * G
        tx += ga[1] * gz - ga[2] * gy
        ty += ga[2] * gx - ga[0] * gz
        tz += ga[0] * gy - ga[1] * gx
    tx -= af.angular_damping * p
    ty -= af.angular_damping * q
    tz -= af.angular_damping * r
    # rotor gyroscopics: −ω × (0, 0, J_r Σ s_i ω_i) and the reaction to rotor acceleration
    h = af.rotor_inertia * spin_sum
    tx -= q * h
    ty += p * h
    tz -= af.rotor_inertia * spin_rate_sum
    inv_m = 1.0 / af.mass
    accx = (rot[0, 0] * fx + rot[0, 1] * fy + rot[0, 2] * fz) * inv_m
    accy = (rot[1, 0] * fx + rot[1, 1] * fy + rot[1, 2] * fz) * inv_m
    accz = (rot[2, 0] * fx + rot[2, 1] * fy + rot[2, 2] * fz) * inv_m + G
    # Euler's equation: I ω̇ = τ − ω × I ω
    inertia = af.inertia
    iwx = inertia[0, 0] * p + inertia[0, 1] * q + inertia[0, 2] * r
    iwy = inertia[1, 0] * p + inertia[1, 1] * q + inertia[1, 2] * r
    iwz = inertia[2, 0] * p + inertia[2, 1] * q + inertia[2, 2] * r
    mx = tx - (q * iwz - r * iwy)
    my = ty - (r * iwx - p * iwz)
    mz = tz - (p * iwy - q * iwx)
    inv = af.inertia_inv
    alx = inv[0, 0] * mx + inv[0, 1] * my + inv[0, 2] * mz
    aly = inv[1, 0] * mx + inv[1, 1] * my + inv[1, 2] * mz
    alz = inv[2, 0] * mx + inv[2, 1] * my + inv[2, 2] * mz
    if af.load_mass > 0.0:
        tension, n, arm = _cable_c(
            x, af, rot, np.array([accx, accy, accz]), np.array([alx, aly, alz])
        )
        if tension > 0.0:
            accx += tension * n[0] * inv_m
            accy += tension * n[1] * inv_m
            accz += tension * n[2] * inv_m
            extra = _mv_c(af.inertia_inv, _cross_c(arm, tension * _mtv_c(rot, n)))
            alx += extra[0]
            aly += extra[1]
            alz += extra[2]
        for k in range(3):
            load_v = x[LOAD_VEL + k]
            out[LOAD_POS + k] = load_v
            out[LOAD_VEL + k] = -(tension * n[k] + af.load_drag * load_v) / af.load_mass
        out[LOAD_VEL + 2] += G
    else:
        tension = 0.0
        for k in range(6):
            out[LOAD_POS + k] = 0.0
    if af.translation_locked:
        accx = accy = accz = 0.0
    out[POS] = x[VEL]
    out[POS + 1] = x[VEL + 1]
    out[POS + 2] = x[VEL + 2]
    out[VEL] = accx
    out[VEL + 1] = accy
    out[VEL + 2] = accz
    qw, qx, qy, qz = x[QUAT], x[QUAT + 1], x[QUAT + 2], x[QUAT + 3]
    out[QUAT] = 0.5 * (-qx * p - qy * q - qz * r)
    out[QUAT + 1] = 0.5 * (qw * p + qy * r - qz * q)
    out[QUAT + 2] = 0.5 * (qw * q + qz * p - qx * r)
    out[QUAT + 3] = 0.5 * (qw * r + qx * q - qy * p)
    out[RATE] = alx
    out[RATE + 1] = aly
    out[RATE + 2] = alz
    return tension


def _cable(x: Vec, af: Airframe, rot: Vec, accel: Vec, alpha: Vec) -> tuple[float, Vec, Vec]:
    """Cable tension (N) from the constraint ``|p_L − p_A| = L`` (with Baumgarte terms),
    zero when slack or when holding the constraint would need a push; the unit vector
    from the attach point to the load (world); the attach arm from the CoG (body)."""
    arm = af.load_attach - af.cog
    w = x[RATE : RATE + 3]
    d = x[LOAD_POS : LOAD_POS + 3] - (x[POS : POS + 3] + _mv_c(rot, arm))
    dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    n = d / max(dist, 1e-9)
    if dist < af.load_length * (1.0 - 1e-6):
        return 0.0, n, arm
    d_rate = x[LOAD_VEL : LOAD_VEL + 3] - (x[VEL : VEL + 3] + _mv_c(rot, _cross_c(w, arm)))
    if af.translation_locked:
        accel = np.zeros(3)
    attach_accel = accel + _mv_c(rot, _cross_c(alpha, arm) + _cross_c(w, _cross_c(w, arm)))
    load_accel = -af.load_drag * x[LOAD_VEL : LOAD_VEL + 3] / af.load_mass
    load_accel[2] += G
    n_b = _mtv_c(rot, n)
    k = _mv_c(rot, _cross_c(_mv_c(af.inertia_inv, _cross_c(arm, n_b)), arm))
    if not af.translation_locked:
        k += n / af.mass
    c = 0.5 * (dist * dist - af.load_length**2)
    rhs = _dot_c(d, load_accel - attach_accel) + _dot_c(d_rate, d_rate)
    rhs += CABLE_DAMPING * _dot_c(d, d_rate) + CABLE_STIFFNESS * c
    tension = rhs / (dist / af.load_mass + _dot_c(d, k))
    return max(tension, 0.0), n, arm


_cable_c = compiled(_cable)
_derivative = compiled(derivative)


def _project_cable(x: Vec, af: Airframe) -> None:
    """Put the load back on the cable sphere if it left it, and if it was moving away,
    stop the separation with an impulse shared by load and body (inelastic jerk)."""
    rot = _rotation(x[QUAT : QUAT + 4])
    arm = af.load_attach - af.cog
    anchor = x[POS : POS + 3] + _mv_c(rot, arm)
    d = x[LOAD_POS : LOAD_POS + 3] - anchor
    dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if dist <= af.load_length:
        return
    n = d / dist
    x[LOAD_POS : LOAD_POS + 3] = anchor + af.load_length * n
    w = x[RATE : RATE + 3]
    d_rate = x[LOAD_VEL : LOAD_VEL + 3] - (x[VEL : VEL + 3] + _mv_c(rot, _cross_c(w, arm)))
    separating = _dot_c(n, d_rate)
    if separating <= 0.0:
        return
    n_b = _mtv_c(rot, n)
    k = _mv_c(rot, _cross_c(_mv_c(af.inertia_inv, _cross_c(arm, n_b)), arm))
    if not af.translation_locked:
        k += n / af.mass
    impulse = separating / (1.0 / af.load_mass + _dot_c(n, k))
    x[LOAD_VEL : LOAD_VEL + 3] -= impulse * n / af.load_mass
    if not af.translation_locked:
        x[VEL : VEL + 3] += impulse * n / af.mass
    x[RATE : RATE + 3] += impulse * _mv_c(af.inertia_inv, _cross_c(arm, n_b))


_project_cable_c = compiled(_project_cable)


def origin_at(x: Vec, cog: Vec) -> Vec:
    """World position of the body origin (the geometric centre mocap tracks), for the
    body-frame CoG ``cog``."""
    rot = _rotation(x[QUAT : QUAT + 4])
    result: Vec = x[POS : POS + 3] - _mv_c(rot, cog)
    return result


def origin_velocity_at(x: Vec, cog: Vec) -> Vec:
    """World velocity of the body origin, for the body-frame CoG ``cog``."""
    rot = _rotation(x[QUAT : QUAT + 4])
    result: Vec = x[VEL : VEL + 3] + _mv_c(rot, _cross_c(x[RATE : RATE + 3], -cog))
    return result


origin_at_compiled = compiled(origin_at)
origin_velocity_at_compiled = compiled(origin_velocity_at)


def origin_position(x: Vec, af: Airframe) -> Vec:
    """:func:`origin_at` the airframe's CoG."""
    result: Vec = origin_at_compiled(x, af.cog)
    return result


def origin_velocity(x: Vec, af: Airframe) -> Vec:
    """:func:`origin_velocity_at` the airframe's CoG."""
    result: Vec = origin_velocity_at_compiled(x, af.cog)
    return result


_origin_position = compiled(origin_position)


def _resolve_ground(x: Vec, af: Airframe, landed: bool) -> tuple[bool, float]:
    """Floor at NED z = 0 under the body origin: a vehicle that reaches it moving down
    (or stays on it) is landed — level at its yaw, at rest. Returns (landed, impact
    speed in m/s, 0 when it did not touch down on this step)."""
    origin = _origin_position(x, af)
    if af.load_mass > 0.0 and x[LOAD_POS + 2] > 0.0:
        x[LOAD_POS + 2] = 0.0
        x[LOAD_VEL : LOAD_VEL + 3] = 0.0
    if af.translation_locked or origin[2] < 0.0:
        return False, 0.0
    if not landed and x[VEL + 2] < 0.0:
        return False, 0.0
    impact = 0.0 if landed else math.sqrt(x[VEL] ** 2 + x[VEL + 1] ** 2 + x[VEL + 2] ** 2)
    _, _, yaw = _euler(x[QUAT : QUAT + 4])
    x[QUAT] = math.cos(yaw / 2)
    x[QUAT + 1] = 0.0
    x[QUAT + 2] = 0.0
    x[QUAT + 3] = math.sin(yaw / 2)
    rot = _rotation(x[QUAT : QUAT + 4])
    level_origin = x[POS : POS + 3] - _mv_c(rot, af.cog)
    x[POS : POS + 3] += np.array([origin[0], origin[1], 0.0]) - level_origin
    x[VEL : VEL + 3] = 0.0
    x[RATE : RATE + 3] = 0.0
    return True, impact


def step(
    x: Vec, throttle: Vec, wind: Vec, af: Airframe, dt: float, landed: bool, work: Vec
) -> tuple[bool, float, float]:
    """Advance ``x`` in place by one RK4 step of ``dt`` (``work``: a 5 × STATE_SIZE
    scratch array); returns ``(landed, impact speed, cable tension at the step's start)``."""
    k1, k2, k3, k4, stage = work[0], work[1], work[2], work[3], work[4]
    tension = _derivative(x, throttle, wind, af, _rotation(x[QUAT : QUAT + 4]), k1)
    for i in range(STATE_SIZE):
        stage[i] = x[i] + 0.5 * dt * k1[i]
    _derivative(stage, throttle, wind, af, _rotation(stage[QUAT : QUAT + 4]), k2)
    for i in range(STATE_SIZE):
        stage[i] = x[i] + 0.5 * dt * k2[i]
    _derivative(stage, throttle, wind, af, _rotation(stage[QUAT : QUAT + 4]), k3)
    for i in range(STATE_SIZE):
        stage[i] = x[i] + dt * k3[i]
    _derivative(stage, throttle, wind, af, _rotation(stage[QUAT : QUAT + 4]), k4)
    for i in range(STATE_SIZE):
        x[i] += (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    norm = math.sqrt(x[QUAT] ** 2 + x[QUAT + 1] ** 2 + x[QUAT + 2] ** 2 + x[QUAT + 3] ** 2)
    for i in range(4):
        x[QUAT + i] /= norm
    if af.load_mass > 0.0:
        _project_cable_c(x, af)
    landed, impact = _resolve_ground_c(x, af, landed)
    return landed, impact, tension


_resolve_ground_c = compiled(_resolve_ground)
rk4_step = compiled(step)
"""Compiled :func:`step`."""
