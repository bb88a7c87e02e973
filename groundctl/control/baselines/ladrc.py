"""LADRC baseline, paper eq. (48), with Gao's linear ESO on the velocity loop."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundctl.control.observers import LESO
from groundctl.control.outer import OuterLoop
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
    Vec,
    VehicleState,
)


@dataclass(frozen=True)
class LADRCConfig:
    """Paper Sec. 4: ``k_A1 = 0.3``, ``k_A2 = 2``, ESO ``β1 = 14, β2 = 49`` (poles at −7)."""

    k_a1: float = 0.3
    k_a2: float = 2.0
    eso_betas: tuple[float, float] = (14.0, 49.0)
    velocity_feedforward: bool = False
    """Add the reference velocity to the position loop's output: not in eq. (48), which
    gives LADRC ``p_d`` alone (on a 1 m circle at 0.5 rad/s it then lags 71°); a
    labelled variant (``ladrc + v_d feed-forward``)."""
    observer_input: str = "realised"
    """What the observer is told was applied: ``realised`` (eq. 3 on the measured
    attitude × commanded thrust) or ``commanded`` (the paper's literal eq. 20); see
    :data:`groundctl.control.thrust.OBSERVER_INPUTS`."""
    limits: OutputLimits = field(default_factory=OutputLimits)

    def __post_init__(self) -> None:
        validate_poles("LADRC", "k_a1", self.k_a1)
        validate_poles("LADRC", "k_a2", self.k_a2)
        validate_poles("LADRC", "eso_betas", self.eso_betas)
        check_observer_input("LADRC", self.observer_input)


class LADRCPositionController(OuterLoop):
    """``u = (k_A2 (k_A1 (p_d − p) − v) − f̂)/b`` per axis (eq. 48); with
    ``velocity_feedforward`` ``k_A1 (p_d − p) + v_d`` inside.

    Model-free as LADRC is: the ESO lumps gravity into ``f̂`` (it starts from the
    gravity prior so every controller begins equal); logged ``f_hat`` is ``f̂ − f_k``.
    """

    def __init__(self, config: LADRCConfig, model: KnownModel, dt: float) -> None:
        self.config = config
        self.model = model
        self.eso = LESO(np.repeat(np.asarray(config.eso_betas)[:, None], 3, axis=1), dt)
        self.b = model.input_gain
        self.f_k = model.known_accel
        self._no_rate = np.full(3, np.nan)
        self.unsettled: tuple[float, VehicleState, AttitudeThrustSetpoint, Vec] | None = None

    def reset(self, state: VehicleState, reference: Reference) -> None:
        self.unsettled = None
        self.eso.reset(state.velocity, self.f_k)

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        v = state.velocity
        v_cmd = self.config.k_a1 * (reference.position - state.position)
        if self.config.velocity_feedforward:
            v_cmd = v_cmd + reference.velocity
        f_total = self.eso.estimate(v)
        accel = self.config.k_a2 * (v_cmd - v)
        u = (accel - f_total) / self.b
        setpoint, applied = setpoint_from_virtual_control(
            u, reference.yaw, self.model, self.config.limits
        )
        self.unsettled = (dt, state, setpoint, applied)
        internals = OuterLoopInternals(f_total - self.f_k, accel, v_cmd, self._no_rate)
        return OuterLoopOutput(setpoint, internals)

    def settle(self) -> None:
        """Advance the ESO on what :meth:`command` applied."""
        assert self.unsettled is not None, "settle() follows command()"
        dt, state, setpoint, applied = self.unsettled
        self.unsettled = None
        known = observer_input(
            self.config.observer_input, self.model, setpoint, applied, state.regulated_attitude
        )
        self.eso.advance(dt, state.velocity, known)
