"""Will this outer loop be stable on the attitude loop the vehicle actually has?
(DESIGN 3.2.4)

The check breaks the loop where groundctl meets the vehicle — at the tilt (or thrust)
setpoint — and measures the controller as implemented, as a black box behind the one
:class:`~groundctl.control.outer.OuterLoopController` interface. A small multisine is
sent into the identified :class:`~groundctl.control.attitude_loop.AttitudeLoopModel`;
its exact steady-state response moves the vehicle; that motion reaches the controller
through the measurement path (mocap samples at their rate through groundctl's velocity
filter, then their latency and, on average over the stream's phase, a zero-order hold
at their rate; the vehicle's own attitude a few ms late); the controller's answer at
each line gives ``L(jω) = −ZOH(jω)·answer/probe``. Gain and phase margins follow, and
the Nyquist criterion — the loop has no unstable open-loop poles, and its integrators
are counted from the low-frequency slope — says whether the closed loop is stable.

The margins are those of the loop broken at the autopilot's input: the gain margin is
how much the attitude loop's (or the thrust's) gain may grow or shrink, the phase margin
how much more lag it may have, before the loop oscillates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.outer import OuterLoopController
from groundctl.control.registry import make_controller
from groundctl.control.rotations import quat_from_euler
from groundctl.control.types import ConfigError, KnownModel, Reference, Vec, VehicleState

Complex = npt.NDArray[np.complex128]
AXES = ("horizontal", "vertical")
MIN_PHASE_MARGIN_DEG = 30.0
MIN_GAIN_MARGIN_DB = 6.0
IGNORED_GAIN_DB = 30.0
"""A phase crossing where ``|L|`` exceeds this (a loop gain that would have to fall 30×)
is not a gain margin: a type-2 loop's phase hugs −180° at low frequency."""
LOW_END_GAIN_DB = 20.0
"""|L| at the lowest line above which its integrators are counted from the slope alone."""
SLOPE_TOLERANCE_DB = 8.0
PHASE_TOLERANCE_DEG = 45.0
"""Nearer crossover the count is trusted only where the slope (dB/decade, from −20 per
integrator) and the phase (from −90° per integrator) both agree with it."""
SHORT_RECORD_S = 51.2
LONG_RECORD_S = 204.8
"""s probed: the short record first, the long one where the short cannot judge."""


class VelocityEstimator(Protocol):
    """Velocity from mocap positions (:class:`groundctl.mocap.source.VelocityFilter`)."""

    def update(self, t: float, position: Vec) -> Vec: ...


@dataclass(frozen=True)
class MeasurementPath:
    """How the vehicle's motion reaches the outer loop."""

    pose_rate_hz: float = 120.0
    pose_latency: float = 0.005
    """s from the pose's instant to its arrival (mocap latency plus transport)."""
    attitude_latency: float = 0.005
    """s: the vehicle's own attitude estimate (ATTITUDE_QUATERNION) on arrival."""
    differentiated: bool = True
    """Velocity by differencing positions (mocap); ``False``: the vehicle's own velocity
    arrives with the position (``--position-source telemetry``)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pose_rate_hz) and self.pose_rate_hz > 0.0):
            raise ConfigError(f"pose rate must be > 0 Hz, got {self.pose_rate_hz!r}")
        for name in ("pose_latency", "attitude_latency"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ConfigError(f"{name} must be in [0, 1] s, got {value!r}")


TELEMETRY_PATH = MeasurementPath(100.0, 0.01, differentiated=False)
"""The vehicle's own LOCAL_POSITION_NED (``--position-source telemetry``): at the 100 Hz
groundctl asks for (EKF2's output rate; a vehicle that streams slower is checked at its
measured rate before arming), about 10 ms late, its velocity from EKF2."""


@dataclass(frozen=True)
class Plant:
    """What a controller is checked against: the vehicle as groundctl models it, its
    attitude loop, the outer loop's rate and how the motion reaches the loop."""

    model: KnownModel
    loop: AttitudeLoopModel
    rate_hz: float
    path: MeasurementPath
    velocity_filter: Callable[[], VelocityEstimator] | None


@dataclass(frozen=True)
class LoopResponse:
    """``L(jω)`` of one axis at the probe's line frequencies."""

    axis: str
    frequency_hz: Vec
    response: Complex


@dataclass(frozen=True)
class AxisMargins:
    axis: str
    stable: bool
    """Nyquist: no closed-loop pole in the right half-plane."""
    phase_margin_deg: float
    crossover_hz: float
    """Where the phase margin is taken (the gain crossover with the least margin)."""
    gain_margin_db: float
    """The smaller of the increase and the decrease of loop gain that destabilise."""
    gain_margin_hz: float
    judged: bool = True
    """False when the band probed does not reach the loop's low-frequency asymptote (|L|
    below 1 at the lowest line, or slope and phase disagreeing on the integrators there):
    the Nyquist count cannot be trusted."""

    def meets(self, phase_margin_deg: float, gain_margin_db: float) -> bool:
        return (
            self.stable
            and self.phase_margin_deg >= phase_margin_deg
            and self.gain_margin_db >= gain_margin_db
        )

    def describe(self) -> str:
        if not self.judged:
            return f"{self.axis}: CANNOT JUDGE (no low-frequency asymptote in the band probed)"
        if not self.stable:
            return f"{self.axis}: UNSTABLE"
        gm = "∞" if math.isinf(self.gain_margin_db) else f"{self.gain_margin_db:.1f} dB"
        at = "" if math.isnan(self.gain_margin_hz) else f" at {self.gain_margin_hz:.2f} Hz"
        pm = (
            "no gain crossover in the band probed"
            if math.isinf(self.phase_margin_deg)
            else f"phase margin {self.phase_margin_deg:.0f}° at {self.crossover_hz:.2f} Hz"
        )
        return f"{self.axis}: {pm}, gain margin {gm}{at}"


@dataclass(frozen=True)
class StabilityReport:
    controller: str
    attitude_loop: AttitudeLoopModel
    axes: tuple[AxisMargins, ...]
    min_phase_margin_deg: float = MIN_PHASE_MARGIN_DEG
    min_gain_margin_db: float = MIN_GAIN_MARGIN_DB

    @property
    def ok(self) -> bool:
        return all(a.meets(self.min_phase_margin_deg, self.min_gain_margin_db) for a in self.axes)

    def describe(self) -> str:
        verdict = "meets" if self.ok else "MISSES"
        need = f"{self.min_phase_margin_deg:g}° / {self.min_gain_margin_db:g} dB"
        return (
            f"{self.controller} {verdict} the margins ({need}) on {self.attitude_loop.describe()}: "
            + "; ".join(a.describe() for a in self.axes)
        )


def _probe_lines(record: float, low_hz: float, high_hz: float, count: int) -> Vec:
    """Line frequencies on exact bins of the record, about log-spaced, with three cycles
    at least (a slower line cannot be told from the drift fitted beside it)."""
    bins = np.unique(np.round(np.geomspace(low_hz, high_hz, count) * record)).astype(int)
    result: Vec = bins[bins >= 3] / record
    return result


def loop_response(
    controller: OuterLoopController,
    model: KnownModel,
    loop: AttitudeLoopModel,
    dt: float,
    axis: str,
    path: MeasurementPath,
    velocity_filter: Callable[[], VelocityEstimator] | None,
    record: float = SHORT_RECORD_S,
    settle: float = SHORT_RECORD_S / 2.0,
    lines: int = 40,
) -> LoopResponse:
    """Measure ``L(jω)`` of ``controller`` (fresh, not yet reset) on ``axis``.

    The vehicle hovers 1 m up at the model's hover thrust; the probe's lines are
    0.002 rad (or normalised thrust) each above 0.5 Hz, falling below it as f² for the
    tilt (the drag leaves the position two integrators) and f⁴ for the thrust (a loop with
    four integrators — CFO2's two, the plant's two — would otherwise answer the slow lines
    with more than its clamps allow). The lowest line has three cycles in the record.
    The motion stays millimetres and every controller answers in its linear range."""
    if axis not in AXES:
        raise ConfigError(f"axis must be one of {AXES}, got {axis!r}")
    if path.differentiated and velocity_filter is None:
        raise ConfigError("a differentiated measurement path needs a velocity filter")
    freq = _probe_lines(record, 3.0 / record, min(8.0, 0.4 / dt), lines)
    omega = 2.0 * math.pi * freq
    k = np.arange(len(freq))
    horizontal = axis == "horizontal"
    amplitude = 0.002 * np.minimum(1.0, (freq / 0.5) ** (2 if horizontal else 4))
    phase = -math.pi * k * (k - 1) / len(freq)  # Schroeder: a low crest factor
    realised = loop.tilt_response(omega) if horizontal else loop.thrust_response(omega)
    to_accel = -model.gravity if horizontal else -model.max_thrust / model.mass
    command = amplitude * np.exp(1j * phase)  # phasors of the probe, sin convention
    s = 1j * omega
    drag = s / (s + loop.drag) if horizontal else np.ones_like(s)  # v̇ = −g θ − d v
    accel = command * realised * to_accel * drag
    hover = np.array([0.0, 0.0, -1.0])
    axis_index = 0 if horizontal else 2
    unit = np.eye(3)[axis_index]

    def at(phasors: Complex, t: npt.NDArray[np.floating[Any]]) -> Vec:
        result: Vec = np.imag(np.exp(1j * np.outer(t, omega)) @ phasors)
        return result

    total = settle + record
    ticks: Vec = np.arange(round(total / dt), dtype=np.float64) * dt
    position = accel / (1j * omega) ** 2
    velocity = accel / (1j * omega)
    if path.differentiated:  # groundctl's filter, run on the samples at the pose rate
        assert velocity_filter is not None
        estimator = velocity_filter()
        samples: Vec = np.arange(math.ceil(total * path.pose_rate_hz)) / path.pose_rate_hz
        moved = at(position, samples)
        estimated = np.empty(len(samples))
        for j, t in enumerate(samples):
            estimated[j] = estimator.update(float(t), hover + moved[j] * unit)[axis_index]
        settled = samples >= settle
        velocity = _line_phasors(samples[settled], estimated[settled], omega)
    # The loop reads a stream that runs on its own clock: on average over the stream's
    # phase, a pose is its latency plus a zero-order hold at the pose rate old. Sampled
    # literally, the beat between the two grids puts products of the strong lines onto
    # the slow ones (the thrust probe's are f⁴ weak) and the verdict hangs on the rate.
    period = 1.0 / path.pose_rate_hz
    seen = np.exp(-1j * omega * path.pose_latency) * (1.0 - np.exp(-1j * omega * period))
    seen /= 1j * omega * period
    positions = at(position * seen, ticks)
    velocities = at(velocity * seen, ticks)
    pose_tilts = at(command * realised * seen, ticks) if horizontal else np.zeros(len(ticks))
    vehicle_tilts = at(command * realised, ticks - path.attitude_latency) if horizontal else None

    reference = Reference(hover.copy())
    controller.reset(VehicleState(hover.copy(), np.zeros(3)), reference)
    answer = np.empty(len(ticks))
    for n in range(len(ticks)):
        q = quat_from_euler(0.0, float(pose_tilts[n]), 0.0)
        q_vehicle = (
            q if vehicle_tilts is None else quat_from_euler(0.0, float(vehicle_tilts[n]), 0.0)
        )
        state = VehicleState(hover + positions[n] * unit, velocities[n] * unit, q, q_vehicle)
        _, pitch, _, thrust = controller.step(dt, state, reference).setpoint.attitude_thrust()
        answer[n] = pitch if horizontal else thrust - model.hover_thrust
    window = ticks >= settle
    phasors = _line_phasors(ticks[window], answer[window], omega)
    hold = np.exp(-0.5j * omega * dt) * np.sinc(omega * dt / (2.0 * math.pi))
    response: Complex = -hold * phasors / command
    return LoopResponse(axis, freq, response)


def describe_gains(overrides: dict[str, Any]) -> str:
    """``k_p = [1.2, 1.2, 2], k_v = …``: a suggestion as a mission's gains table reads."""

    def number(value: Any) -> str:
        if isinstance(value, list | tuple):
            return "[" + ", ".join(number(v) for v in value) + "]"
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    return ", ".join(f"{key} = {number(value)}" for key, value in overrides.items())


def _line_phasors(t: Vec, x: Vec, omega: Vec) -> Complex:
    """Each line's phasor ``X`` (``x ∋ Im(X e^{jωt})``), fitted by least squares together
    with a quadratic drift: a controller whose observer is in the loop holds integrators
    (``1/(1 − H) = D/s²`` for CFO2), so its start-up transient grows as a ramp or a
    parabola, which a plain Fourier sum would spread over every line."""
    tau = (t - t[0]) / (t[-1] - t[0])
    columns = [np.ones_like(t), tau, tau * tau]
    columns += [f(np.outer(t, omega)[:, k]) for k in range(len(omega)) for f in (np.sin, np.cos)]
    coefficients = np.linalg.lstsq(np.stack(columns, axis=1), x, rcond=None)[0][3:]
    result: Complex = coefficients[0::2] + 1j * coefficients[1::2]
    return result


def margins(response: LoopResponse, points: int = 4000) -> AxisMargins:
    """Gain and phase margins of ``L(jω)`` and the Nyquist verdict, on a dense log grid
    interpolated (magnitude in dB, unwrapped phase) between the measured lines."""
    f = response.frequency_hz
    gain_db = 20.0 * np.log10(np.abs(response.response))
    phase = np.unwrap(np.angle(response.response))
    # Integrators at low frequency: the slope of |L| over the lowest octave (fitted: a
    # single line can be a few dB off, its probe being the weakest), -20 dB/decade each,
    # says how many to within one; of the two counts either side, the one whose -90°
    # each the phase agrees with.
    low = max(2, int(np.count_nonzero(f <= 2.0 * f[0])))
    slope = float(np.polyfit(np.log10(f[:low]), gain_db[:low], 1)[0])
    by_slope = max(0.0, -slope / 20.0)

    def phase_miss(n: int) -> float:
        return float(abs((phase[0] + n * math.pi / 2 + math.pi) % (2.0 * math.pi) - math.pi))

    integrators = min(
        {math.floor(by_slope), math.ceil(by_slope)},
        key=lambda n: (phase_miss(n), abs(n - by_slope)),
    )
    phase += 2.0 * math.pi * round((-integrators * math.pi / 2 - phase[0]) / (2.0 * math.pi))
    grid = np.geomspace(f[0], f[-1], points)
    log_f = np.log10(f)
    g = np.interp(np.log10(grid), log_f, gain_db)
    ph = np.interp(np.log10(grid), log_f, phase)
    loop = 10.0 ** (g / 20.0) * np.exp(1j * ph)
    one_plus = np.unwrap(np.angle(1.0 + loop))
    one_plus += 2.0 * math.pi * round((ph[0] - one_plus[0]) / (2.0 * math.pi))
    # Closed-loop RHP poles Z = -(arg(1 + L) at high frequency)/π (module docstring).
    unstable = round(-one_plus[-1] / math.pi)
    low_end_phase = math.degrees(phase[0]) + 90.0 * integrators
    judged = bool(gain_db[0] >= LOW_END_GAIN_DB) or bool(
        gain_db[0] > 0.0
        and abs(slope + 20.0 * integrators) <= SLOPE_TOLERANCE_DB
        and abs(low_end_phase) <= PHASE_TOLERANCE_DEG
    )
    stable = judged and unstable <= 0 and g[-1] < 0.0
    pm, wc = math.inf, math.nan
    for i in np.nonzero(np.diff(np.sign(g)))[0]:
        x = g[i] / (g[i] - g[i + 1])
        at_phase = math.degrees(ph[i] + x * (ph[i + 1] - ph[i]))
        margin = (at_phase + 180.0 + 180.0) % 360.0 - 180.0
        if margin < pm:
            pm, wc = margin, float(grid[i] * (grid[i + 1] / grid[i]) ** x)
    gm, wg = math.inf, math.nan
    turns = (ph + math.pi) / (2.0 * math.pi)  # integer where the phase is -180° + k·360°
    for i in np.nonzero(np.diff(np.floor(turns)))[0]:
        crossing = math.floor(max(turns[i], turns[i + 1]))  # the integer between them
        x = (crossing - turns[i]) / (turns[i + 1] - turns[i])
        level = abs(g[i] + x * (g[i + 1] - g[i]))
        if level < min(gm, IGNORED_GAIN_DB):
            gm, wg = level, float(grid[i] * (grid[i + 1] / grid[i]) ** x)
    return AxisMargins(response.axis, bool(stable), pm, wc, gm, wg, judged)


def check(name: str, config: Any, plant: Plant, axes: Sequence[str] = AXES) -> StabilityReport:
    """Margins of controller ``name`` with ``config`` on ``plant``. An axis whose loop
    gain is still near 1 at the lowest line of the short record (a slow crossover, as
    LADRC's without feed-forward) is measured again on a record four times as long."""
    dt = 1.0 / plant.rate_hz

    def measure(axis: str, record: float) -> AxisMargins:
        response = loop_response(
            make_controller(name, plant.model, dt, config),
            plant.model,
            plant.loop,
            dt,
            axis,
            plant.path,
            plant.velocity_filter,
            record=record,
            settle=record / 2.0,
        )
        return margins(response)

    measured = []
    for axis in axes:
        result = measure(axis, SHORT_RECORD_S)
        if not result.judged:
            result = measure(axis, LONG_RECORD_S)
        measured.append(result)
    return StabilityReport(name, plant.loop, tuple(measured))
