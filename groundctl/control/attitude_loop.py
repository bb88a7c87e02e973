"""The vehicle's attitude loop as the outer loop sees it: the tilt it realises for a tilt
setpoint, and the thrust it realises for a thrust setpoint (DESIGN 3.2.4).

The outer loop's plant is ``v̇ = f + b u_realised`` with ``u_realised = A(s) u_commanded``.
A real autopilot's ``A(s)`` is anything but ideal: PX4's attitude P (MC_ROLL_P 4) over its
rate PID lags an offboard attitude setpoint by ~0.25 s. This model — a delay and a first-
or second-order lag, fitted by ``groundctl identify`` — is what the stability check
(:mod:`groundctl.control.stability`) judges every outer controller against.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from groundctl.control.jit import compiled
from groundctl.control.types import ConfigError, Vec

Complex = npt.NDArray[np.complex128]


@dataclass(frozen=True)
class AttitudeLoopModel:
    """``A(s) = K e^{−τs}/(1 + T s)`` (``order`` 1) or
    ``K ω_n² e^{−τs}/(s² + 2ζω_n s + ω_n²)`` (``order`` 2) from tilt setpoint to tilt; the
    thrust loop ``e^{−τ_T s}/(1 + T_T s)``. Times in s, ``ω_n`` in rad/s."""

    order: int = 1
    delay: float = 0.0
    time_constant: float = 0.0
    """Order 1: ``T``; 0 with ``delay`` 0 is an ideal attitude loop (the design model)."""
    natural_frequency: float = 0.0
    """Order 2: ``ω_n``."""
    damping: float = 0.0
    """Order 2: ``ζ``."""
    gain: float = 1.0
    thrust_time_constant: float = 0.0
    thrust_delay: float = 0.0
    drag: float = 0.0
    """1/s: the translational plant's linear drag, ``v̇ = −g θ − d v`` (rotor drag; PX4's
    SIH models ``SIH_KDV/SIH_MASS``). It adds phase lead ``atan(d/ω)`` to the loop."""

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise ConfigError(f"attitude loop order must be 1 or 2, got {self.order!r}")
        for name in ("delay", "time_constant", "thrust_time_constant", "thrust_delay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 5.0):
                raise ConfigError(f"attitude loop {name} must be in [0, 5] s, got {value!r}")
        if not (math.isfinite(self.drag) and 0.0 <= self.drag <= 10.0):
            raise ConfigError(f"drag must be in [0, 10] 1/s, got {self.drag!r}")
        if not (math.isfinite(self.gain) and 0.05 <= self.gain <= 20.0):
            raise ConfigError(f"attitude loop gain must be in [0.05, 20], got {self.gain!r}")
        if self.order == 2:
            if not (math.isfinite(self.natural_frequency) and self.natural_frequency >= 0.1):
                raise ConfigError(
                    f"attitude loop natural_frequency must be >= 0.1 rad/s, "
                    f"got {self.natural_frequency!r}"
                )
            if not (math.isfinite(self.damping) and 0.02 <= self.damping <= 10.0):
                raise ConfigError(
                    f"attitude loop damping must be in [0.02, 10], got {self.damping!r}"
                )

    def tilt_response(self, omega: npt.ArrayLike) -> Complex:
        """``A(jω)`` at angular frequencies ``omega`` (rad/s)."""
        s: Complex = 1j * np.asarray(omega, dtype=np.complex128)
        denominator: Complex = 1.0 + self.time_constant * s
        if self.order == 2:
            wn, zeta = self.natural_frequency, self.damping
            denominator = (s * s + 2.0 * zeta * wn * s + wn**2) / wn**2
        return np.asarray(self.gain * np.exp(-self.delay * s) / denominator, dtype=np.complex128)

    def thrust_response(self, omega: npt.ArrayLike) -> Complex:
        """Realised over commanded thrust at angular frequencies ``omega`` (rad/s)."""
        s = 1j * np.asarray(omega, dtype=np.float64)
        response = np.exp(-self.thrust_delay * s) / (1.0 + self.thrust_time_constant * s)
        return np.asarray(response, dtype=np.complex128)

    def equivalent_lag(self, frequency_hz: float) -> float:
        """s: the tilt response's phase lag at ``frequency_hz`` as a time delay."""
        omega = 2.0 * math.pi * frequency_hz
        phase = float(np.unwrap(np.angle(self.tilt_response([1e-3, omega])))[-1])
        return -phase / omega

    def describe(self) -> str:
        if self.order == 1:
            shape = f"first order, T {self.time_constant * 1e3:.0f} ms"
        else:
            shape = f"second order, ω_n {self.natural_frequency:.2f} rad/s, ζ {self.damping:.2f}"
        return (
            f"{shape}, delay {self.delay * 1e3:.0f} ms, gain {self.gain:.2f} "
            f"(lag {self.equivalent_lag(0.85) * 1e3:.0f} ms at 0.85 Hz); thrust "
            f"T {self.thrust_time_constant * 1e3:.0f} ms, delay {self.thrust_delay * 1e3:.0f} ms; "
            f"drag {self.drag:.2f}/s"
        )


def channel_step(
    phi_early: Vec,
    gamma_early: Vec,
    phi_late: Vec,
    gamma_late: Vec,
    x: Vec,
    queue: Vec,
    head: Vec,
    work: Vec,
    command: float,
) -> float:
    """One step of a :class:`LoopChannel` (a kernel, :mod:`groundctl.control.jit`): the
    state ``x`` over the delay's fraction of the step on the oldest queued command, then
    over the rest of it on the next; ``queue`` is the delay line (a ring, ``head[0]`` its
    oldest slot), ``work`` scratch of ``x``'s size. Returns the realised value."""
    i = int(head[0])
    older = queue[i]
    queue[i] = command
    i = (i + 1) % queue.shape[0]
    head[0] = i
    newer = queue[i]
    n = x.shape[0]
    for r in range(n):
        acc = 0.0
        for c in range(n):
            acc += phi_early[r, c] * x[c]
        work[r] = acc + gamma_early[r] * older
    for r in range(n):
        acc = 0.0
        for c in range(n):
            acc += phi_late[r, c] * work[c]
        x[r] = acc + gamma_late[r] * newer
    return float(x[0])


compiled_channel_step = compiled(channel_step)


class LoopChannel:
    """One channel of the attitude loop, exact over each plant step for a command held
    over it (zero-order hold): the rational part's state, fed the command ``delay`` late
    — over a step, the command of ``n + 1`` steps ago for the delay's fraction ``f`` of a
    step, then that of ``n`` steps ago (:func:`channel_step`)."""

    def __init__(self, model: AttitudeLoopModel, dt: float, tilt: bool, start: float) -> None:
        delay = model.delay if tilt else model.thrust_delay
        gain = model.gain if tilt else 1.0
        if tilt and model.order == 2:
            wn, zeta = model.natural_frequency, model.damping
            a = np.array([[0.0, 1.0], [-(wn**2), -2.0 * zeta * wn]])
            b = np.array([0.0, gain * wn**2])
        else:
            tau = model.time_constant if tilt else model.thrust_time_constant
            a = np.array([[-1.0 / max(tau, 1e-6)]])
            b = np.array([gain / max(tau, 1e-6)])
        whole = math.floor(delay / dt + 1e-9)
        fraction = delay - whole * dt
        self.early = self._hold(a, b, fraction)
        self.late = self._hold(a, b, dt - fraction)
        self.gain, self.length = gain, whole + 1
        self.x = np.zeros(len(b))
        self.work = np.zeros(len(b))
        self.queue = np.zeros(self.length)
        self.head = np.zeros(1)
        self.reset(start)

    def reset(self, value: float) -> None:
        """At rest on ``value`` commanded for as long as the delay."""
        self.x[:] = 0.0
        self.x[0] = self.gain * value
        self.queue[:] = value
        self.head[0] = 0.0

    @staticmethod
    def _hold(a: Vec, b: Vec, span: float) -> tuple[Vec, Vec]:
        from scipy.linalg import expm

        phi = expm(a * span)
        return phi, np.linalg.solve(a, (phi - np.eye(len(b))) @ b)

    def arrays(self) -> tuple[Vec, Vec, Vec, Vec, Vec, Vec, Vec, Vec]:
        """:func:`channel_step`'s arguments but the command: matrices, state, delay line."""
        (phi_e, gamma_e), (phi_l, gamma_l) = self.early, self.late
        return phi_e, gamma_e, phi_l, gamma_l, self.x, self.queue, self.head, self.work

    def step(self, command: float) -> float:
        """Advance one step with ``command`` issued at its start; the realised value
        (the compiled kernel: the prediction's and the tuner's inner loop)."""
        return float(compiled_channel_step(*self.arrays(), command))


IDEAL = AttitudeLoopModel()
"""The paper's design assumption (eq. 1): the attitude is what was commanded."""


def simulate(model: AttitudeLoopModel, t: Vec, command: Vec, tilt: bool = True) -> Vec:
    """The realised response at times ``t`` to ``command`` held between its samples
    (zero-order hold, as a setpoint stream is): the tilt loop, or with ``tilt=False``
    the thrust loop. Exact: the state is propagated by the rational part's matrix
    exponential over every interval between the samples and the delayed switching
    instants ``t + delay``. Starts at rest on ``command[0]``."""
    from scipy.linalg import expm

    t = np.asarray(t, dtype=np.float64)
    u = np.asarray(command, dtype=np.float64)
    delay = model.delay if tilt else model.thrust_delay
    if tilt and model.order == 2:
        wn, zeta, gain = model.natural_frequency, model.damping, model.gain
        a = np.array([[0.0, 1.0], [-(wn**2), -2.0 * zeta * wn]])
        b = np.array([0.0, gain * wn**2])
    else:
        tau = model.time_constant if tilt else model.thrust_time_constant
        gain = model.gain if tilt else 1.0
        if tau <= 0.0:  # no lag: the delayed, held command itself
            index = np.searchsorted(t + delay, t, side="right") - 1
            return gain * u[np.clip(index, 0, None)]
        a = np.array([[-1.0 / tau]])
        b = np.array([gain / tau])
    steps: dict[float, tuple[Vec, Vec]] = {}

    def propagate(x: Vec, dt: float, value: float) -> Vec:
        key = round(dt, 12)
        if key not in steps:
            phi = expm(a * dt)
            steps[key] = (phi, np.linalg.solve(a, (phi - np.eye(len(b))) @ b))
        phi, gamma = steps[key]
        result: Vec = phi @ x + gamma * value
        return result

    events = np.union1d(t, t + delay)
    x = np.zeros(len(b))
    x[0] = gain * u[0]
    out = np.empty_like(u)
    out[0] = x[0]
    k = 1
    for start, stop in itertools.pairwise(events):
        if start >= t[-1]:
            break
        j = int(np.searchsorted(t + delay, start, side="right")) - 1  # command in force
        x = propagate(x, float(stop - start), float(u[max(j, 0)]))
        while k < len(t) and t[k] <= stop + 1e-12:
            out[k] = x[0]
            k += 1
    return out
