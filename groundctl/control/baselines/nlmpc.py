"""NLMPC baseline: receding-horizon control of the translational dynamics with input bounds.

Paper Table 3: horizon ``N = 10``, ``u ∈ [−5, 5]``, ``Q = diag(1, 0.5)``, ``R = 0.1``.
After the exact thrust-vector inversion (eq. 3–4) the translational model from commanded
acceleration ``a`` to ``(p, v)`` is a double integrator per axis, so the nonlinear MPC on
that model is a box-constrained QP, solved here to convergence every tick (closed form
when no bound is active, accelerated projected gradient otherwise). Choices the paper
leaves open, stated: ``u`` is that acceleration in m/s²; predictions step
``prediction_dt = 0.1 s`` (a 1 s horizon); the reference is extrapolated at its current
velocity (every controller is given ``p_d`` and ``v_d``, as MCPCC is). Two helpers the
paper does not describe are options, each making a labelled variant: ``offset_free``
(an integrating-disturbance estimate, the same linear ESO, β = 14, 49, that LADRC uses,
fed the applied input) and ``reference_acceleration`` (the reference extrapolated at
its exact acceleration ``a_d``).
"""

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
class NLMPCConfig:
    """Paper Table 3 plus the stated choices of the module docstring."""

    horizon: int = 10
    u_min: float = -5.0
    u_max: float = 5.0
    q_position: float = 1.0
    q_velocity: float = 0.5
    r_input: float = 0.1
    prediction_dt: float = 0.1
    offset_free: bool = False
    """Estimate and cancel a lumped disturbance (a variant: ``nlmpc + offset-free LESO``)."""
    disturbance_betas: tuple[float, float] = (14.0, 49.0)
    """The offset-free estimate's LESO gains (used with ``offset_free``)."""
    reference_acceleration: bool = False
    """Extrapolate the reference at ``a_d`` (a variant: ``nlmpc + a_d``); else at ``v_d``."""
    observer_input: str = "realised"
    """What the observer is told was applied: ``realised`` (eq. 3 on the measured
    attitude × commanded thrust) or ``commanded`` (the paper's literal eq. 20); see
    :data:`groundctl.control.thrust.OBSERVER_INPUTS`."""
    tolerance: float = 1e-7
    max_iterations: int = 500
    limits: OutputLimits = field(default_factory=OutputLimits)

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ConfigError(f"NLMPC horizon must be an integer >= 1, got {self.horizon!r}")
        if not (
            np.isfinite(self.u_min) and np.isfinite(self.u_max) and self.u_min < 0 < self.u_max
        ):
            raise ConfigError(
                f"NLMPC bounds need u_min < 0 < u_max, got [{self.u_min!r}, {self.u_max!r}]"
            )
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise ConfigError(f"NLMPC max_iterations must be >= 1, got {self.max_iterations!r}")
        for name in ("q_position", "q_velocity", "r_input", "prediction_dt", "tolerance"):
            validate_poles("NLMPC", name, getattr(self, name))
        validate_poles("NLMPC", "disturbance_betas", self.disturbance_betas)
        check_observer_input("NLMPC", self.observer_input)


def condensed_qp(config: NLMPCConfig) -> tuple[Vec, Vec, Vec]:
    """``(H, F, w)`` of the per-axis cost ``½ aᵀ H a + (F e0 − w a_ref)ᵀ a`` over the
    horizon, from ``e_{k+1} = A e_k + B (a_k − a_ref)`` with ``A = [[1, T], [0, 1]]``,
    ``B = [T²/2, T]`` and stage cost ``e_kᵀ Q e_k`` (k = 1..N) + ``R a_k²``."""
    n, t = config.horizon, config.prediction_dt
    a = np.array([[1.0, t], [0.0, 1.0]])
    b = np.array([t * t / 2.0, t])
    sx = np.zeros((2 * n, 2))
    su = np.zeros((2 * n, n))
    power = np.eye(2)
    for k in range(n):
        power = a @ power
        sx[2 * k : 2 * k + 2] = power
        for j in range(k + 1):
            su[2 * k : 2 * k + 2, j] = np.linalg.matrix_power(a, k - j) @ b
    q = np.kron(np.eye(n), np.diag([config.q_position, config.q_velocity]))
    hessian = 2.0 * (su.T @ q @ su + config.r_input * np.eye(n))
    gain_e0 = 2.0 * su.T @ q @ sx
    gain_ref = 2.0 * su.T @ q @ su @ np.ones(n)
    return hessian, gain_e0, gain_ref


class NLMPCPositionController(OuterLoop):
    """Per axis: minimise the horizon cost under ``u_min ≤ a_k ≤ u_max``, apply ``a_0``
    through ``u = (a_0 − f̂ − f_k)/b`` (eq. 6)."""

    def __init__(self, config: NLMPCConfig, model: KnownModel, dt: float) -> None:
        self.config = config
        self.model = model
        self.hessian, self.gain_e0, self.gain_ref = condensed_qp(config)
        self.hessian_inv = np.linalg.inv(self.hessian)
        self.step_size = 1.0 / float(np.linalg.eigvalsh(self.hessian)[-1])
        self.observer = LESO(np.repeat(np.asarray(config.disturbance_betas)[:, None], 3, 1), dt)
        self.b = model.input_gain
        self.f_k = model.known_accel
        self.plan = np.zeros((3, config.horizon))
        self.iterations = 0
        self._no_rate = np.full(3, np.nan)
        self.unsettled: tuple[float, VehicleState, AttitudeThrustSetpoint, Vec] | None = None

    def reset(self, state: VehicleState, reference: Reference) -> None:
        self.unsettled = None
        self.observer.reset(state.velocity)
        self.plan = np.zeros((3, self.config.horizon))

    def solve(self, e0: Vec, a_ref: Vec) -> Vec:
        """Optimal input sequences, shape ``(3, N)``, for errors ``e0`` of shape ``(3, 2)``."""
        cfg = self.config
        linear = e0 @ self.gain_e0.T - a_ref[:, None] * self.gain_ref[None, :]
        plan: Vec = -linear @ self.hessian_inv
        if np.all((plan >= cfg.u_min) & (plan <= cfg.u_max)):
            self.iterations = 0
            return plan
        x = np.clip(
            np.concatenate([self.plan[:, 1:], self.plan[:, -1:]], axis=1), cfg.u_min, cfg.u_max
        )
        y, t = x, 1.0
        self.iterations = cfg.max_iterations
        for iteration in range(1, cfg.max_iterations + 1):
            x_next = np.clip(y - self.step_size * (y @ self.hessian + linear), cfg.u_min, cfg.u_max)
            t_next = (1.0 + np.sqrt(1.0 + 4.0 * t * t)) / 2.0
            y = x_next + ((t - 1.0) / t_next) * (x_next - x)
            converged = float(np.max(np.abs(x_next - x))) < cfg.tolerance
            x, t = x_next, t_next
            if converged:
                self.iterations = iteration
                break
        result: Vec = x
        return result

    def command(self, dt: float, state: VehicleState, reference: Reference) -> OuterLoopOutput:
        cfg, v = self.config, state.velocity
        f_hat = self.observer.estimate(v) if cfg.offset_free else np.zeros(3)
        e0 = np.stack([state.position - reference.position, v - reference.velocity], axis=1)
        a_ref = reference.acceleration if cfg.reference_acceleration else np.zeros(3)
        self.plan = self.solve(e0, a_ref)
        accel = self.plan[:, 0].copy()
        u = (accel - f_hat - self.f_k) / self.b
        setpoint, applied = setpoint_from_virtual_control(u, reference.yaw, self.model, cfg.limits)
        self.unsettled = (dt, state, setpoint, applied) if cfg.offset_free else None
        estimate = f_hat if cfg.offset_free else self._no_rate
        internals = OuterLoopInternals(estimate, accel, reference.velocity, self._no_rate)
        return OuterLoopOutput(setpoint, internals)

    def settle(self) -> None:
        """Advance the offset-free variant's LESO on what :meth:`command` applied."""
        if self.unsettled is None:  # the literal NLMPC has no observer
            return
        dt, state, setpoint, applied = self.unsettled
        self.unsettled = None
        known = observer_input(
            self.config.observer_input, self.model, setpoint, applied, state.regulated_attitude
        )
        self.observer.advance(dt, state.velocity, known + self.f_k)
