"""Predicted tracking on a trajectory, through the loop model the stability check uses
(DESIGN 3.2.4): the controller as implemented, stepping at its rate on the identified
attitude loop (:class:`~groundctl.control.attitude_loop.AttitudeLoopModel`: the tilt and
thrust it realises for those commanded, with their delays), the translational plant with
its drag, and the measurement path (poses at their rate and latency, velocity through
groundctl's filter or from the vehicle). No noise and no wind: the error is what the
loop's own lags leave on this trajectory, the part gains can change.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from groundctl.control.attitude_loop import LoopChannel
from groundctl.control.registry import make_controller
from groundctl.control.rotations import quat_from_euler, rotation_from_quat
from groundctl.control.stability import Plant
from groundctl.control.types import ConfigError, Reference, Vec, VehicleState

SUBSTEPS = 4
"""Plant steps per controller step."""
SETTLE = 3.0
"""s flown before the scored window, from the reference's state there."""


class Trajectory(Protocol):
    duration: float

    def at(self, t: float) -> Reference: ...


@dataclass(frozen=True)
class Prediction:
    rmse: float
    """m, over the scored window."""
    max_error: float
    """m, the largest distance from the reference there."""
    peak_tilt_deg: float
    """The largest realised tilt."""
    t: Vec = field(default_factory=lambda: np.empty(0))
    """Mission time (s) of each scored error."""
    error: Vec = field(default_factory=lambda: np.empty(0))
    """m, the distance from the reference at each of :attr:`t`."""

    def error_near(self, at: float, span: float = 0.5) -> float:
        """The largest error within ``span`` s of mission time ``at`` (NaN outside)."""
        near = np.abs(self.t - at) <= span
        return float(self.error[near].max()) if near.any() else math.nan


def predict(
    name: str,
    config: Any,
    plant: Plant,
    trajectory: Trajectory,
    window: tuple[float, float],
) -> Prediction:
    """Fly controller ``name`` with ``config`` on ``plant`` along ``trajectory`` over
    ``window`` (mission time), starting :data:`SETTLE` s before it on the reference's
    state; the error is scored in the window."""
    start, end = window
    end = min(end, trajectory.duration)
    if not end > start:
        raise ConfigError(f"an empty window to predict over: {window}")
    dt = 1.0 / plant.rate_hz
    fine = dt / SUBSTEPS
    model, loop, path = plant.model, plant.loop, plant.path
    controller = make_controller(name, model, dt, config)
    t = max(0.0, start - SETTLE)
    first = trajectory.at(t)
    p, v = first.position.astype(float).copy(), first.velocity.astype(float).copy()
    hover = model.hover_thrust
    roll_loop = LoopChannel(loop, fine, True, 0.0)
    pitch_loop = LoopChannel(loop, fine, True, 0.0)
    thrust_loop = LoopChannel(loop, fine, False, hover)
    tilt = (0.0, 0.0)
    yaw = 0.0
    history: deque[tuple[float, Vec, Vec, tuple[float, float]]] = deque(maxlen=4096)
    history.append((t, p.copy(), v.copy(), tilt))
    velocity = plant.velocity_filter() if path.differentiated and plant.velocity_filter else None
    controller.reset(VehicleState(p.copy(), v.copy()), first)
    lag_steps = max(0, round(path.pose_latency / fine))
    vehicle_lag = max(0, round(path.attitude_latency / fine))
    pose_period, next_pose = 1.0 / path.pose_rate_hz, t
    seen_p, seen_v, seen_tilt = p.copy(), v.copy(), tilt
    errors: list[float] = []
    times: list[float] = []
    peak = 0.0
    drag = np.array([loop.drag, loop.drag, 0.0])
    lift = model.max_thrust / model.mass
    while t < end:
        if t >= next_pose - 1e-9:  # a new pose: the state as it was a latency ago
            _, seen_p, true_v, seen_tilt = history[max(0, len(history) - 1 - lag_steps)]
            seen_v = true_v if velocity is None else velocity.update(t, seen_p)
            next_pose += pose_period
        vehicle_tilt = history[max(0, len(history) - 1 - vehicle_lag)][3]
        state = VehicleState(seen_p, seen_v, quat_from_euler(*seen_tilt, yaw),
                             quat_from_euler(*vehicle_tilt, yaw))  # fmt: skip
        reference = trajectory.at(t)
        roll_c, pitch_c, yaw_c, thrust_c = controller.step(
            dt, state, reference
        ).setpoint.attitude_thrust()
        yaw = float(yaw_c)
        for _ in range(SUBSTEPS):
            tilt = (roll_loop.step(roll_c), pitch_loop.step(pitch_c))
            thrust = min(max(thrust_loop.step(thrust_c), 0.0), 1.0)
            body_z = rotation_from_quat(quat_from_euler(*tilt, yaw))[:, 2]
            accel = -body_z * thrust * lift + np.array([0.0, 0.0, model.gravity]) - drag * v
            p = p + v * fine + 0.5 * accel * fine * fine
            v = v + accel * fine
            t += fine
            history.append((t, p.copy(), v.copy(), tilt))
        peak = max(peak, math.degrees(math.acos(min(1.0, math.cos(tilt[0]) * math.cos(tilt[1])))))
        if start <= t <= end:
            errors.append(float(np.linalg.norm(p - trajectory.at(t).position)))
            times.append(t)
        if not np.all(np.isfinite(p)) or float(np.linalg.norm(p - reference.position)) > 50.0:
            return Prediction(math.inf, math.inf, peak)
    error = np.asarray(errors)
    return Prediction(float(np.sqrt(np.mean(error**2))), float(error.max()), peak,
                      np.asarray(times), error)  # fmt: skip
