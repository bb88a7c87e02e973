"""The autopilot's own position controller as a flight's controller: groundctl streams
the mission's reference as position + velocity + acceleration setpoints (the acceleration
PX4's feed-forward) and PX4's mc_pos_control flies them (what a user would otherwise fly),
scored like any flight."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundctl.control.outer import OuterLoop
from groundctl.control.types import (
    KnownModel,
    OuterLoopInternals,
    OuterLoopOutput,
    PositionVelocitySetpoint,
    Reference,
    Setpoint,
    VehicleState,
)


@dataclass(frozen=True)
class OnboardConfig:
    """Nothing to tune from the ground: the gains are the autopilot's parameters."""


class ReferenceStream(OuterLoop):
    """The reference's position, velocity, acceleration and yaw, every tick."""

    def __init__(self, config: OnboardConfig, model: KnownModel, dt: float) -> None:
        self.config = config
        nan3 = np.full(3, np.nan)
        self.internals = OuterLoopInternals(nan3, nan3, nan3, nan3)

    def reset(self, state: VehicleState, reference: Reference) -> None:
        return None

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        return OuterLoopOutput(self.standby(reference, reference.yaw, 0.0), self.internals)

    def standby(self, reference: Reference, yaw: float, thrust: float) -> Setpoint:
        """The reference itself: the autopilot holds its first point until it moves."""
        return PositionVelocitySetpoint(
            reference.position.copy(), reference.velocity.copy(), reference.yaw,
            reference.acceleration.copy(),
        )  # fmt: skip
