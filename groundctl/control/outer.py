"""The outer-loop interface and the paper's position P + velocity MCPCC (DESIGN 3.2).

Every outer-loop controller (``cfo-mcpcc``, ``ieso-mcpcc`` and the baselines) takes a
:class:`VehicleState` and a :class:`Reference` each tick and returns an attitude-thrust
setpoint plus its internals. The observer inside MCPCC is a swappable part: CFO2 for
``cfo-mcpcc``, IESO for ``ieso-mcpcc``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from groundctl.control.differentiators import HOD2
from groundctl.control.laws import mcpcc_first_order
from groundctl.control.observers import FirstOrderObserver
from groundctl.control.poles import validate_poles
from groundctl.control.thrust import (
    check_observer_input,
    observer_input,
    setpoint_from_virtual_control,
)
from groundctl.control.types import (
    AttitudeThrustSetpoint,
    KnownModel,
    OuterLoopInternals,
    OuterLoopOutput,
    OutputLimits,
    Reference,
    Setpoint,
    Vec,
    VehicleState,
    vec3,
)

Triple = tuple[float, float, float]


class OuterLoopController(Protocol):
    """One tick of position control: state + reference → setpoint. A tick is
    :meth:`command` then :meth:`settle`: the runtime sends the setpoint in between, so
    what only serves the next tick (an observer's advance) is off the pose → setpoint
    path; :meth:`step` is the two in one."""

    def reset(self, state: VehicleState, reference: Reference) -> None:
        """Start from ``state`` with observers at rest and no disturbance estimate."""
        ...

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        """This tick's output for a step of ``dt`` s."""
        ...

    def settle(self) -> None:
        """Finish the step :meth:`command` began."""
        ...

    def step(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        """:meth:`command`, then :meth:`settle`."""
        ...

    def land_detector(self, in_air: bool) -> None:
        """The vehicle's land detector, every tick (PX4's position controller gates its
        hover-thrust estimator on it)."""
        ...

    def standby(self, reference: Reference, yaw: float, thrust: float) -> Setpoint:
        """What to stream while the vehicle is asked for OFFBOARD, before the first tick:
        PX4 wants setpoints first. ``thrust`` holds the vehicle where it is (0 on the
        ground, hover in the air)."""
        ...


class OuterLoop:
    """What most controllers share: :meth:`step` is :meth:`command` then :meth:`settle`
    (nothing to settle unless a controller says so), no use for the land detector, and
    a level attitude at ``yaw`` to stand by with."""

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        raise NotImplementedError

    def step(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        output = self.command(dt, state, reference)
        self.settle()
        return output

    def settle(self) -> None:
        return None

    def land_detector(self, in_air: bool) -> None:
        return None

    def standby(self, reference: Reference, yaw: float, thrust: float) -> Setpoint:
        return AttitudeThrustSetpoint(0.0, 0.0, yaw, thrust)


@dataclass(frozen=True)
class MCPCCConfig:
    """Position P + velocity MCPCC, paper Table 2 (x, y, z)."""

    k_p: Triple = (0.5, 0.5, 5.5)
    """Position gain ``k_ip`` (1/s), eq. (8)."""
    k_v: Triple = (6.0, 6.0, 6.0)
    """Velocity-error pole ``k_iv`` (1/s): ``ė = −k_iv e``, eq. (12)."""
    hod_c: Triple = (5.0, 5.0, 5.0)
    """HOD2 pole ``c_i`` (rad/s), eq. (36)."""
    observer_omega: Triple = (3.0, 3.0, 3.0)
    """Observer pole ``ω`` (CFO2, eq. 23) or ``ω_e`` (IESO, eq. 33) in rad/s."""
    observer_input: str = "realised"
    """What the observer is told was applied: ``realised`` (eq. 3 on the measured
    attitude × commanded thrust) or ``commanded`` (the paper's literal eq. 20); see
    :data:`groundctl.control.thrust.OBSERVER_INPUTS`."""
    limits: OutputLimits = field(default_factory=OutputLimits)

    def __post_init__(self) -> None:
        for name in ("k_p", "k_v", "hod_c", "observer_omega"):
            validate_poles("MCPCC", name, vec3(getattr(self, name), name))
        check_observer_input("MCPCC", self.observer_input)


class MCPCCPositionController(OuterLoop):
    """Position P (eq. 8–9) → HOD2 on ``v'_d`` (eq. 35–36) → observer → MCPCC (eq. 39)
    → desired attitude and thrust (eq. 3–4, DESIGN 3.2.5–6)."""

    def __init__(
        self,
        config: MCPCCConfig,
        model: KnownModel,
        dt: float,
        observer: FirstOrderObserver,
    ) -> None:
        self.config = config
        self.model = model
        self.k_p = vec3(config.k_p, "k_p")
        self.k_v = vec3(config.k_v, "k_v")
        self.hod = HOD2(vec3(config.hod_c, "hod_c"), dt)
        self.observer = observer
        self.b = model.input_gain
        self.f_k = model.known_accel
        self.unsettled: tuple[float, VehicleState, AttitudeThrustSetpoint, Vec] | None = None

    def reset(self, state: VehicleState, reference: Reference) -> None:
        self.unsettled = None
        v_ref = self.k_p * (reference.position - state.position) + reference.velocity
        self.hod.reset(v_ref)
        self.observer.reset(state.velocity)

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        """This tick's setpoint, from the observer's estimate before it advances."""
        v = state.velocity
        v_ref = self.k_p * (reference.position - state.position) + reference.velocity
        _, v_ref_rate = self.hod.step(dt, v_ref)
        f_hat = self.observer.estimate(v)
        error = v_ref - v
        accel = self.k_v * error + v_ref_rate
        u = mcpcc_first_order(self.k_v, error, v_ref_rate, f_hat, self.f_k, self.b)
        setpoint, applied = setpoint_from_virtual_control(
            u, reference.yaw, self.model, self.config.limits
        )
        self.unsettled = (dt, state, setpoint, applied)
        return OuterLoopOutput(setpoint, OuterLoopInternals(f_hat, accel, v_ref, v_ref_rate))

    def settle(self) -> None:
        """Advance the observer on what this tick's :meth:`command` applied
        (eq. 20–23 / 33), ready for the next one."""
        assert self.unsettled is not None, "settle() follows command()"
        dt, state, setpoint, applied = self.unsettled
        self.unsettled = None
        known = observer_input(
            self.config.observer_input, self.model, setpoint, applied, state.regulated_attitude
        )
        self.observer.advance(dt, state.velocity, known + self.f_k)
