"""Han's NLADRC baseline: fhan tracking differentiator + fhan NLSEF + fal NESO.

Paper Table 3: ``r_TD = 100, h_TD = 1, c = 6, r = 200, h = 25, β01..03 = 45, 600, 2000,
δ = 0.01, h_ESO = 1``. The paper gives the ``h`` factors without units; Han's discrete
ADRC measures them in sampling steps (``h`` is the step, ``h0 = k h``), and a 1 s step
could not run ``β01 = 45``, so they are read as multiples of the control period ``dt``.
Inside ``|e| ≤ δ`` the NESO's linearisation has poles near ``−16.9 ± 73j`` rad/s, which
forward Euler keeps stable only for ``dt < 6.0 ms``: the published settings need an
outer loop faster than 100 Hz (the registry runs NLADRC at 250 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundctl.control.differentiators import HanTD, fhan
from groundctl.control.observers import NESO
from groundctl.control.outer import OuterLoop
from groundctl.control.poles import validate_poles
from groundctl.control.thrust import (
    check_observer_input,
    observer_input,
    setpoint_from_virtual_control,
)
from groundctl.control.types import (
    AttitudeThrustSetpoint,
    ConfigError,
    KnownModel,
    OuterLoopInternals,
    OuterLoopOutput,
    OutputLimits,
    Reference,
    Vec,
    VehicleState,
)


@dataclass(frozen=True)
class NLADRCConfig:
    """Han's NLADRC on the position loop, paper Table 3 (``h_*`` in control periods)."""

    r_td: float = 100.0
    h_td: float = 1.0
    c_nlsef: float = 6.0
    r_nlsef: float = 200.0
    h_nlsef: float = 25.0
    beta01: float = 45.0
    beta02: float = 600.0
    beta03: float = 2000.0
    delta_eso: float = 0.01
    observer_input: str = "realised"
    """What the observer is told was applied: ``realised`` (eq. 3 on the measured
    attitude × commanded thrust) or ``commanded`` (the paper's literal eq. 20); see
    :data:`groundctl.control.thrust.OBSERVER_INPUTS`."""
    limits: OutputLimits = field(default_factory=OutputLimits)

    def __post_init__(self) -> None:
        for name in ("r_td", "c_nlsef", "r_nlsef", "beta01", "beta02", "beta03", "delta_eso"):
            validate_poles("NLADRC", name, getattr(self, name))
        for name in ("h_td", "h_nlsef"):
            if not (getattr(self, name) >= 1.0):
                raise ConfigError(f"NLADRC {name} is in control periods and must be >= 1")
        check_observer_input("NLADRC", self.observer_input)


class NLADRCPositionController(OuterLoop):
    """Per axis on ``p̈ = f + b u``: TD ``(v1, v2)`` on ``p_d``; NESO ``(z1, z2, z3)`` on ``p``;
    ``u0 = −fhan(v1 − z1, c (v2 − z2), r, h1)``; ``u = (u0 − z3)/b``.

    Logged ``f_hat`` is ``z3 − f_k`` (the NESO lumps gravity, like the LESO of LADRC).
    """

    def __init__(self, config: NLADRCConfig, model: KnownModel, dt: float) -> None:
        self.config = config
        self.model = model
        self.td = HanTD(config.r_td, config.h_td * dt, dt)
        self.neso = NESO(config.beta01, config.beta02, config.beta03, config.delta_eso, dt)
        self.h1 = config.h_nlsef * dt
        self.b = model.input_gain
        self.f_k = model.known_accel
        self._no_rate = np.full(3, np.nan)
        self.unsettled: tuple[float, VehicleState, AttitudeThrustSetpoint, Vec] | None = None

    def reset(self, state: VehicleState, reference: Reference) -> None:
        self.unsettled = None
        self.td.reset(reference.position, reference.velocity)
        self.neso.reset(state.position, state.velocity, self.f_k)

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        v1, v2 = self.td.step(dt, reference.position)
        z1, z2, z3 = self.neso.estimate()
        cfg = self.config
        accel = -fhan(v1 - z1, cfg.c_nlsef * (v2 - z2), cfg.r_nlsef, self.h1)
        u = (accel - z3) / self.b
        setpoint, applied = setpoint_from_virtual_control(u, reference.yaw, self.model, cfg.limits)
        self.unsettled = (dt, state, setpoint, applied)
        internals = OuterLoopInternals(z3 - self.f_k, accel, v2, self._no_rate)
        return OuterLoopOutput(setpoint, internals)

    def settle(self) -> None:
        """Advance the NESO on what :meth:`command` applied."""
        assert self.unsettled is not None, "settle() follows command()"
        dt, state, setpoint, applied = self.unsettled
        self.unsettled = None
        known = observer_input(
            self.config.observer_input, self.model, setpoint, applied, state.regulated_attitude
        )
        self.neso.advance(dt, state.position, known)
