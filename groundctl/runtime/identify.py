"""``groundctl identify``: hover, excite, fit, write a vehicle file.

The vehicle takes off to 1 m under a slow, well-damped position hold (the attitude loop
is not known yet), hovers, and for two periods of 20 s gets bounded multisines added
to its roll, pitch and thrust setpoints (:func:`groundctl.control.identification.design_excitation`,
4° and 0.04 peak by default), under the guard like any flight. From the flight's
``ticks.csv``: the attitude loop's response at the excited lines (sent setpoint → the
autopilot's own attitude estimate, or the mocap's with its latency taken out), the thrust
loop's (sent thrust → vertical acceleration from the mocap position), the hover thrust
from the steady hover before the excitation; the fits; a vehicle file and a Bode plot.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control import identification as ident
from groundctl.control.attitude_loop import AttitudeLoopModel
from groundctl.control.types import G, Vec
from groundctl.logs.writer import read_ticks
from groundctl.mission.schema import Mission, parse_mission
from groundctl.mission.vehicle_model import VehicleModel, vehicle_model_toml

EXCITATION_START = 9.0
"""s of mission time: about 3.7 s of (min-jerk) take-off, then a settled hover."""

HOLD_MISSION = """
[mission]
name = "identify"
description = "hover 1 m up under bounded attitude and thrust excitation, then land"

[controller]
name = "cfo-mcpcc"
rate_hz = 100.0

[controller.gains]
why = "a slow, well-damped hold: the attitude loop is not known yet"
k_p = [0.5, 0.5, 1.5]
k_v = [1.5, 1.5, 2.0]
observer_omega = [0.7, 0.7, 0.7]

[[segment]]
type = "takeoff"
altitude = 1.0
speed = 0.5

[[segment]]
type = "hover"
duration = {hover}

[[segment]]
type = "land"
speed = 0.4

[guard]
geofence_min = [-2.0, -2.0, -2.0]
geofence_max = [2.0, 2.0, 0.5]
"""


def identification_mission(excitation: ident.Excitation) -> Mission:
    """Take off, hover through the excitation (and a little after), land."""
    return parse_mission(HOLD_MISSION.format(hover=f"{excitation.end:.2f}"), "<identify>")


@dataclass(frozen=True)
class Identification:
    model: VehicleModel
    tilt_fit: ident.Fit
    thrust_fit: ident.ThrustFit
    frequency_hz: dict[str, Vec]
    """Lines per input: roll, pitch, thrust."""
    measured: dict[str, Any]
    """Complex responses per input (tilt: setpoint → attitude; thrust: → a_z)."""
    tilt_source: str
    weights: dict[str, Vec]
    """Per tilt line, its weight in the fit (``identification.excitation_share``)."""

    def summary(self) -> str:
        m = self.model
        loop = m.attitude_loop
        assert loop is not None
        return (
            f"hover thrust {m.hover_thrust:.3f} (thrust-loop gain says "
            f"{self.thrust_fit.hover_thrust:.3f}); attitude loop: {loop.describe()}; fit "
            f"error {self.tilt_fit.error:.1%} (tilt), {self.thrust_fit.error:.1%} (thrust); "
            f"tilt measured on the {self.tilt_source}"
        )


def analyse(ticks: dict[str, Vec], excitation: ident.Excitation, name: str) -> Identification:
    """Fit the loops to one identification flight's ticks (see the module docstring)."""
    t = ticks["t"]
    window = excitation.window
    inside = (t >= window[0]) & (t < window[1])
    dt = float(np.median(np.diff(t)))

    def unhold(freq: Vec) -> Vec:
        """The setpoint is a 100 Hz staircase: its hold is not the vehicle's."""
        omega = 2 * math.pi * freq
        result: Vec = np.exp(-0.5j * omega * dt) * np.sinc(omega * dt / (2 * math.pi))
        return result

    own = np.all(np.isfinite(ticks["vehicle_roll"][inside]))
    measured: dict[str, Any] = {}
    freqs = {"roll": excitation.roll.frequency_hz, "pitch": excitation.pitch.frequency_hz,
             "thrust": excitation.thrust.frequency_hz}  # fmt: skip
    weights: dict[str, Vec] = {}
    excited = np.array([excitation(x) for x in t[inside]])
    latency = ticks["pose_latency"][inside]
    pose_delay = float(np.mean(np.nan_to_num(latency))) + float(np.mean(ticks["mocap_age"][inside]))
    for column, axis in enumerate(("roll", "pitch")):
        f = freqs[axis]
        sent = ident.fourier(t[inside], ticks[f"sp_{axis}"][inside], f)
        weights[axis] = ident.excitation_share(
            sent, ident.fourier(t[inside], excited[:, column], f)
        )
        out = ticks[f"vehicle_{axis}"] if own else ticks[axis]
        h = ident.response(t, ticks[f"sp_{axis}"], out, f, window) / unhold(f)
        if not own:  # the mocap's pose is late by its latency and its age at the tick
            h = h * np.exp(2j * math.pi * f * pose_delay)
        measured[axis] = h
    f = freqs["thrust"]
    z = ident.response(t, ticks["sp_thrust"], ticks["z"], f, window)
    accel = z * (2j * math.pi * f) ** 2 * np.exp(2j * math.pi * f * pose_delay) / unhold(f)
    measured["thrust"] = accel
    thrust = ident.fit_thrust_loop(f, accel, G)
    loop_thrust = AttitudeLoopModel(thrust_time_constant=thrust.time_constant,
                                    thrust_delay=thrust.delay)  # fmt: skip
    both = np.concatenate([freqs["roll"], freqs["pitch"]])
    order = np.argsort(both)
    tilt = ident.fit_attitude_loop(
        both[order], np.concatenate([measured["roll"], measured["pitch"]])[order], loop_thrust,
        np.concatenate([weights["roll"], weights["pitch"]])[order],
    )  # fmt: skip
    drag = []
    for axis, position, sign in (("roll", "y", 1.0), ("pitch", "x", -1.0)):
        f = freqs[axis]
        tilt_out = ticks[f"vehicle_{axis}"] if own else ticks[axis]
        tilt_phasor = ident.fourier(t[inside], tilt_out[inside], f)
        moved = ident.fourier(t[inside], ticks[position][inside], f)
        moved = moved * np.exp(2j * math.pi * f * pose_delay)
        # readable where the motion is: below 1.2 Hz the position answers millimetres
        readable = weights[axis] * (f <= 1.2)
        drag.append(ident.fit_drag(f, tilt_phasor, moved, sign, readable, G))
    tilt = replace(tilt, model=replace(tilt.model, drag=float(np.mean(drag))))
    steady = (t >= excitation.start - 4.0) & (t < excitation.start)
    hover = ident.hover_thrust(ticks["sp_thrust"][steady], ticks["roll"][steady],
                               ticks["pitch"][steady])  # fmt: skip
    model = VehicleModel(name, hover, tilt.model)
    source = "autopilot's own attitude" if own else "mocap attitude (latency taken out)"
    return Identification(model, tilt, thrust, freqs, measured, source, weights)


def write_results(result: Identification, folder: Path, out: Path, vehicle: str) -> None:
    """The vehicle file ``out``, plus ``identification.json`` and ``identification.png``
    (Bode plot: measured lines and the fit) in the flight's ``folder``."""

    def numbers(values: Any) -> list[float]:
        return [round(float(v), 6) for v in values]

    record: dict[str, Any] = {
        "vehicle": vehicle,
        "flight": str(folder),
        "tilt_source": result.tilt_source,
        "tilt_fit_error": round(result.tilt_fit.error, 4),
        "thrust_fit_error": round(result.thrust_fit.error, 4),
        "hover_thrust_from_thrust_gain": round(result.thrust_fit.hover_thrust, 4),
    }
    for axis in ("roll", "pitch"):
        h = result.measured[axis]
        record[f"{axis}_frequency_hz"] = numbers(result.frequency_hz[axis])
        record[f"{axis}_gain"] = numbers(np.abs(h))
        record[f"{axis}_phase_deg"] = numbers(np.degrees(np.unwrap(np.angle(h))))
        record[f"{axis}_weight"] = numbers(result.weights[axis])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(vehicle_model_toml(result.model, record), encoding="utf-8")
    (folder / "identification.json").write_text(json.dumps(record, indent=2), encoding="utf-8")
    plot_bode(
        folder / "identification.png",
        {axis: (result.frequency_hz[axis], result.measured[axis]) for axis in ("roll", "pitch")},
        {"fit": result.model.attitude_loop} if result.model.attitude_loop else {},
        f"{result.model.name}: attitude loop ({vehicle})",
    )


def plot_bode(
    path: Path,
    measured: dict[str, tuple[Vec, Any]],
    models: dict[str, AttitudeLoopModel],
    title: str,
) -> None:
    """Gain and phase of measured tilt responses (points) and models (lines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (gain, phase) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for label, (f, h) in measured.items():
        gain.semilogx(f, np.abs(h), "o", label=label)
        phase.semilogx(f, np.degrees(np.unwrap(np.angle(h))), "o", label=label)
    dense = np.geomspace(0.1, 5.0, 200)
    for label, model in models.items():
        h = model.tilt_response(2 * math.pi * dense)
        gain.semilogx(dense, np.abs(h), "-", label=label)
        phase.semilogx(dense, np.degrees(np.unwrap(np.angle(h))), "-", label=label)
    gain.set_ylabel("gain (attitude / setpoint)")
    phase.set_ylabel("phase (deg)")
    phase.set_xlabel("frequency (Hz)")
    gain.set_title(title)
    for ax in (gain, phase):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def identify_from_log(folder: Path, excitation: ident.Excitation, name: str) -> Identification:
    ticks = {k: np.asarray(v) for k, v in read_ticks(folder).items()}
    return analyse(ticks, excitation, name)
