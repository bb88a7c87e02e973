"""groundctl on real PX4 SITL (SIH), mocap lab: what issue 14 requires, measured.

Each configuration is flown ``INTEROP_FLIGHTS`` times (5 by default) on the circle
(``missions/circle.toml``: 1 m, 0.5 m/s, two laps) with the identified vehicle file
``missions/vehicles/px4-sih.toml``, unless the test says otherwise.
"""

from __future__ import annotations

import json
import math
import re
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundctl.control.registry import CONTROLLERS
from groundctl.mission.vehicle_model import load_vehicle_model
from tests.interop.conftest import FLIGHTS, RESULTS, ROOT, Lab, fly

pytestmark = pytest.mark.timeout(3600)
ONBOARD = "px4-position"


def flights(lab: Lab, folder: Path, controller: str, configuration: str, **kw: object) -> list:
    return [fly(lab, folder, controller, configuration, **kw) for _ in range(FLIGHTS)]


@pytest.mark.parametrize("controller", [*CONTROLLERS, ONBOARD])
def test_the_circle_completes_with_every_controller(lab, tmp_path, controller):
    done = flights(lab, tmp_path, controller, "circle")
    lost = [f.reason for f in done if not f.completed]
    assert not lost, f"{controller} lost control: {lost}"
    if controller == "cfo-mcpcc":
        assert max(f.rmse for f in done) <= 0.03


def test_cfo_mcpcc_beats_px4s_own_position_controller_by_four():
    """≤ 0.25 × PX4's mc_pos_control flying the same circle from position + velocity
    setpoints (both measured above, in this run)."""
    by = {c: [f.rmse for f in RESULTS if f.configuration == "circle" and f.controller == c
              and f.completed] for c in ("cfo-mcpcc", ONBOARD)}  # fmt: skip
    assert by["cfo-mcpcc"] and by[ONBOARD], "run with the circle flights above"
    assert statistics.mean(by["cfo-mcpcc"]) <= 0.25 * statistics.mean(by[ONBOARD])


def test_cfo_mcpcc_keeps_control_when_the_mass_steps_up_mid_circle(lab, tmp_path):
    """SIH_MASS 1.0 → 1.3 kg at 14 s of mission time, through PX4's parameter: a payload
    on the real autopilot (the vehicle file still says 1.0 kg's hover thrust)."""
    done = []
    for _ in range(FLIGHTS):
        lab.px4("param", "set", "SIH_MASS", "1.0")
        stepped = []

        def step_mass(line: str, stepped: list = stepped) -> None:
            found = re.search(r"\bt\s+([\d.]+)/", line)
            if found and float(found.group(1)) >= 14.0 and not stepped:
                stepped.append(lab.px4("param", "set", "SIH_MASS", "1.3"))

        done.append(fly(lab, tmp_path, "cfo-mcpcc", "circle, mass step",
                        "SIH_MASS 1.0 → 1.3 kg at 14 s", on_line=step_mass))  # fmt: skip
        assert stepped, "the mass step was not applied"
    lost = [f.reason for f in done if not f.completed]
    assert not lost, f"lost control: {lost}"
    assert max(f.rmse for f in done) <= 0.05


@pytest.mark.parametrize("controller", [*CONTROLLERS, ONBOARD])
def test_every_controller_flies_on_px4s_own_position(lab, tmp_path, controller):
    """``--position-source telemetry`` in the mocap lab: groundctl forwards the mocap and
    flies on PX4's LOCAL_POSITION_NED (EKF2 fusing that vision, 100 Hz), the mocap only
    logged beside it; scored on the pose flown, like every flight, and against mocap.
    missions/circle-telemetry.toml: circle.toml with the 0.10 m bar of a flight on an
    estimate."""
    mission = ROOT / "missions" / "circle-telemetry.toml"
    done = flights(lab, tmp_path, controller, "circle, telemetry", pose_source="telemetry",
                   mission=mission)  # fmt: skip
    lost = [f.reason for f in done if not f.completed]
    assert not lost, f"{controller} lost control: {lost}"
    assert all(math.isfinite(f.metrics["witness_rmse_m"]) for f in done)
    if controller == "cfo-mcpcc":
        assert max(f.rmse for f in done) <= 0.10


def test_the_default_vehicle_model_flies_the_1_kg_vehicle(lab, tmp_path):
    """No vehicle file: groundctl believes the mission's 2.125 kg standard airframe."""
    done = flights(lab, tmp_path, "cfo-mcpcc", "circle, default model", model=None)
    lost = [f.reason for f in done if not f.completed]
    assert not lost, f"lost control: {lost}"


def test_the_paper_literal_observer_input_is_refused_before_arming(lab, tmp_path):
    """Table 2's gains with the commanded observer input: the check predicts instability
    on PX4's attitude loop and refuses before arming, with a gain set that would do."""
    mission = tmp_path / "literal.toml"
    text = (ROOT / "missions" / "circle.toml").read_text()
    table = r"\[controller\.gains\]\n(?:[^\[\n].*\n|\n)*"  # up to the next table
    literal = '[controller.gains]\nwhy = "Table 2"\nobserver_input = "commanded"\n\n'
    text = re.sub(table, literal, text, count=1)
    mission.write_text(text)
    refused = fly(lab, tmp_path, "cfo-mcpcc", "refused", mission=mission)
    assert refused.returncode == 2
    assert "Refused before arming" in refused.output and "UNSTABLE" in refused.output
    assert "groundctl tune" in refused.output
    assert "arm:" not in refused.output  # no arming command was sent
    RESULTS.remove(refused)


def seconds_ago(listener_output: str) -> float:
    """How long ago PX4 last published a topic, from its listener's ``(N seconds ago)``."""
    found = re.search(r"timestamp: \d+ \(([\d.]+) seconds ago\)", listener_output)
    assert found, listener_output
    return float(found.group(1))


def test_another_stations_hold_mid_circle_hands_the_vehicle_over(lab, tmp_path):
    """A second MAVLink client on PX4's GCS link switches the vehicle to Hold 10 s into
    the circle: groundctl yields at once and PX4 holds; from then on PX4 hears no offboard
    setpoint (its offboard_control_mode topic stops) and no command of groundctl's, and
    groundctl waits, logging, until the other client has landed the vehicle and PX4 has
    disarmed it; it exits with its own code (3)."""
    import threading
    import time

    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=250,
                                     source_component=190, dialect="common")  # fmt: skip
    system = lab.instance + 1
    assert gcs.wait_heartbeat(timeout=30) is not None
    seen: dict[str, object] = {}

    def land() -> None:
        seen["offboard"] = seconds_ago(lab.px4("listener", "offboard_control_mode"))
        seen["status"] = lab.px4("listener", "vehicle_status")
        gcs.mav.command_long_send(system, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0)  # AUTO.LAND

    def on_line(line: str) -> None:
        found = re.search(r"\bt\s+([\d.]+)/", line)
        if found and float(found.group(1)) >= 10.0 and "hold" not in seen:
            gcs.mav.command_long_send(system, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)  # AUTO.LOITER
            seen["hold"] = time.monotonic()
        if "→ yielded: YIELDED" in line and "yielded" not in seen:
            seen["yielded"] = time.monotonic()
            threading.Timer(4.0, land).start()

    flight = fly(lab, tmp_path, "cfo-mcpcc", "circle, another station's Hold at 10 s",
                 "AUTO.LOITER from a second client", on_line=on_line)  # fmt: skip
    gcs.close()
    assert flight.returncode == 3, flight.output[-3000:]
    assert flight.yielded and not flight.metrics["lost_control"]
    assert re.search(r"YIELDED: HOLD by another source at t = 1\d\.\d s", flight.output)
    assert float(seen["yielded"]) - float(seen["hold"]) < 2.0  # the next heartbeat or two
    assert float(seen["offboard"]) > 3.5, "PX4 heard offboard setpoints after the yield"
    after = flight.output[flight.output.index("→ yielded") :]
    assert not re.search(r"\b(land|hold|offboard start|arm): ", after), after
    assert "disarmed" in after
    assert "circle, another station's Hold at 10 s" in {f.configuration for f in RESULTS}


def identify(lab: Lab | None, folder: Path, name: str) -> dict:
    """groundctl identify on the lab (or on sim-bridge's PX4 loop with ``lab=None``)."""
    out = folder / f"{name}.toml"
    target = (["--sim", "--vehicle", "px4-sih", "--inner", "px4"] if lab is None
              else ["--connect", lab.connect, "--mocap", lab.mocap])  # fmt: skip
    result = subprocess.run(
        [sys.executable, "-m", "groundctl.cli", "identify", *target, "--out", str(out),
         "--log-dir", str(folder / "logs")], cwd=ROOT, capture_output=True, text=True,
        timeout=400, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    flight = Path(re.search(r"Bode plot (\S+)/identification.png", result.stdout).group(1))
    return json.loads((flight / "identification.json").read_text()) | {"file": str(out)}


IDENTIFICATIONS = 3
BAND = (0.3, 3.0)


def pooled(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Lines of roll and pitch (one symmetric vehicle) averaged over the runs."""
    freq = np.concatenate([runs[0]["roll_frequency_hz"], runs[0]["pitch_frequency_hz"]])
    response = np.mean([np.concatenate([
        np.array(r[f"{a}_gain"]) * np.exp(1j * np.radians(r[f"{a}_phase_deg"]))
        for a in ("roll", "pitch")]) for r in runs], axis=0)  # fmt: skip
    order = np.argsort(freq)
    return freq[order], response[order]


def test_sim_bridges_px4_loop_reproduces_px4s_measured_attitude_response(lab, tmp_path):
    """Three identifications each of PX4 SITL and of sim-bridge's PX4 loop on the SIH
    airframe: the fitted responses agree within 15 % in gain and 10° in phase from
    0.3 to 3 Hz; PX4's lag at 0.85 Hz is the issue's ~0.24 s. Writes the Bode plot."""
    from groundctl.runtime.identify import plot_bode

    px4 = [identify(lab, tmp_path, f"px4-{i}") for i in range(IDENTIFICATIONS)]
    sim = [identify(None, tmp_path, f"sim-{i}") for i in range(IDENTIFICATIONS)]
    fits = {side: [load_vehicle_model(r["file"]).attitude_loop for r in runs]
            for side, runs in (("px4", px4), ("sim", sim))}  # fmt: skip
    dense = np.geomspace(*BAND, 60) * 2 * math.pi
    curves = {side: np.mean([m.tilt_response(dense) for m in models], axis=0)
              for side, models in fits.items()}  # fmt: skip
    gain = np.abs(curves["sim"]) / np.abs(curves["px4"]) - 1
    phase = np.degrees(np.angle(curves["sim"] / curves["px4"]))
    lag = statistics.mean(m.equivalent_lag(0.85) for m in fits["px4"])
    measured = {"PX4 SITL (mean of 3)": pooled(px4), "sim-bridge px4 loop (mean of 3)": pooled(sim)}
    plot_bode(ROOT / "docs" / "px4-attitude-bode.png", measured,
              {"PX4 SITL fit": fits["px4"][0], "sim-bridge fit": fits["sim"][0]},
              "attitude loop: PX4 SITL (SIH) vs sim-bridge's px4 inner loop")  # fmt: skip
    summary = {"px4_lag_0.85Hz_s": lag, "worst_gain": float(np.max(np.abs(gain))),
               "worst_phase_deg": float(np.max(np.abs(phase))),
               "px4": [m.describe() for m in fits["px4"]],
               "sim": [m.describe() for m in fits["sim"]]}  # fmt: skip
    (ROOT / "docs" / "px4-attitude-bode.json").write_text(json.dumps(summary, indent=2))
    assert 0.20 <= lag <= 0.27
    assert np.max(np.abs(gain)) <= 0.15
    assert np.max(np.abs(phase)) <= 10.0


def test_lab_params_sets_a_px4_up_for_a_mocap_lab(gps_lab):
    """``groundctl lab-params --set`` on a PX4 still on its GPS defaults: every value of
    the table reads back from PX4 itself."""
    from labspec.lab_params import VISION_LAB

    result = subprocess.run(
        [sys.executable, "-m", "groundctl.cli", "lab-params", "--set", "--connect",
         gps_lab.connect], cwd=ROOT, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    for p in VISION_LAB:
        shown = gps_lab.px4("param", "show", p.name)
        value = float(re.search(rf"{p.name} \[\d+,\d+\] : ([-\d.]+)", shown).group(1))
        assert value == pytest.approx(p.value), shown


def test_a_flight_leaves_px4s_log_in_its_folder_on_its_clock(lab, tmp_path):
    """PX4's ULog of the flight is downloaded into its folder, pyulog reads it, and
    px4.csv puts PX4's attitude estimate on ticks.csv's clock: the mocap's roll and pitch
    (at their exposure, arrival less the latency NatNet reports) line up with PX4's within
    10 ms."""
    from pyulog import ULog

    from groundctl.logs.px4_log import read_px4
    from groundctl.logs.writer import read_ticks
    from groundctl.mocap.alignment import delay

    flight = fly(lab, tmp_path, "cfo-mcpcc", "circle, PX4's log")
    assert flight.completed, flight.output[-3000:]
    (folder,) = [p for p in (tmp_path / "logs").iterdir() if p.is_dir()]
    names = {d.name for d in ULog(str(folder / "px4.ulg")).data_list}
    assert {"vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_local_position"} <= names
    ticks = {k: np.asarray(v) for k, v in read_ticks(folder).items()}
    px4 = read_px4(folder / "px4.csv")
    flown = (ticks["guard_tripped"] < 0.5) & np.isfinite(ticks["pose_latency"])
    exposed = (ticks["pose_arrival"] - ticks["pose_latency"])[flown]
    for angle in ("roll", "pitch"):
        lag = delay(exposed, np.degrees(ticks[angle][flown]), px4["time"],
                    np.degrees(px4[angle]), most=0.1, min_swing=1.0)  # fmt: skip
        assert lag is not None and lag.correlation > 0.9, angle
        assert abs(lag.seconds) <= 0.010, f"{angle}: {lag}"
    events = (folder / "events.log").read_text()
    assert "PX4 log" in events
    # drawn on a thread once the log is in: PX4's attitude beside groundctl's
    assert (folder / "attitude.png").stat().st_size > 0
    # the flight's loop above the machine's other programs, or said why not
    assert re.search(r"priority: (niceness -5|runs at niceness -?\d+, not -5: raising)", events)


def test_an_origin_set_again_by_another_program_is_refused_before_arming(lab, tmp_path):
    """A second MAVLink client keeps setting the global origin at the field's altitude, as
    a MAVROS node or a second station does: PX4's local position jumps ~489 m; the
    estimate gate refuses the flight, names the cause, and nothing is armed."""
    import threading

    from pymavlink import mavutil

    other = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=251,
                                       source_component=190, dialect="common")  # fmt: skip
    assert other.wait_heartbeat(timeout=30) is not None
    stop = threading.Event()

    def keep_setting() -> None:
        while not stop.wait(0.5):
            other.mav.set_gps_global_origin_send(lab.instance + 1, 473977420, 85455940, 488000)

    threading.Thread(target=keep_setting, daemon=True).start()
    try:
        flight = fly(lab, tmp_path, "cfo-mcpcc", "circle, origin set again by another program",
                     "SET_GPS_GLOBAL_ORIGIN at 488 m from a second client")  # fmt: skip
    finally:
        stop.set()
        other.close()
    RESULTS.remove(flight)
    assert flight.returncode == 2, flight.output[-3000:]
    assert "refused before arming, nothing armed" in flight.output
    assert re.search(r"gate estimate: FAIL .*global origin moved", flight.output), flight.output[
        -3000:
    ]
    assert "arm: " not in flight.output


@pytest.mark.parametrize(
    ("extra", "found"),
    [(("--mocap-up", "z", "--stand-at", "1.5,1"), "--mocap-frame z-up-flu"),
     (("--mocap-yaw", "90"), "--mocap-yaw 9")],
    ids=["z-up", "yaw-90"],
)  # fmt: skip
def test_lab_check_finds_the_mocaps_frame_on_px4(tmp_path, extra, found):
    """lab-check on PX4 SITL, the vehicle on the ground: a Motive streaming Z up (the
    vehicle away from the mocap's origin: on the floor only one frame puts it), and a mocap
    world turned 90° from north (PX4's magnetometer; SIH's field declines ~3°). It never
    arms."""
    from tests.interop.conftest import start_lab, stop_lab

    lab = start_lab(tmp_path, extra=extra)
    try:
        result = subprocess.run(
            [sys.executable, "-m", "groundctl.cli", "lab-check", "--connect", lab.connect,
             "--mocap", lab.mocap, "--still", "5", "--turn", "0"],
            cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
        )  # fmt: skip
    finally:
        stop_lab(lab)
    out = result.stdout
    assert result.returncode == 1, out + result.stderr[-2000:]
    fly_with = re.search(r"fly with: groundctl fly MISSION (.*) \.\.\.", out)
    assert fly_with is not None and found in fly_with.group(1), out
    if "yaw" in found:
        yaw = int(re.search(r"--mocap-yaw (-?\d+)", fly_with.group(1)).group(1))
        assert abs(yaw - 90) <= 10, out
    assert "Armed" not in (tmp_path / "px4.log").read_text(errors="replace")


SOFT = ("--param", "MC_ROLL_P=2", "--param", "MC_PITCH_P=2", "--param", "SIH_MASS=1.4")
"""A softer vehicle than SIH's: attitude P 2 instead of 6.5, 1.4 kg instead of 1."""


@pytest.mark.parametrize(
    ("vehicle", "extra", "bound"),
    [("px4-sih.toml", (), 0.035), ("px4-sih-soft.toml", SOFT, 0.045)],
    ids=["sih", "soft"],
)
def test_a_tuned_mission_keeps_the_margins_and_flies_the_circle_as_measured(
    tmp_path, vehicle, extra, bound
):
    """groundctl tune on the identified vehicle (missions/vehicles: PX4 SITL's SIH, and the
    softer one identified by groundctl identify on px4-lab with those parameters) writes
    a mission whose gains keep 30° / 6 dB; it flies the circle on that PX4 within ``bound``.
    Measured: on SIH 0.022 m (tune predicts 0.025); on the soft one 0.032-0.040 m over five
    flights (tune predicts 0.048), so 0.035 m failed it about every other flight."""
    from tests.interop.conftest import start_lab, stop_lab

    model = ROOT / "missions" / "vehicles" / vehicle
    tuned = tmp_path / "tuned.toml"
    result = subprocess.run(
        [sys.executable, "-m", "groundctl.cli", "tune", str(ROOT / "missions" / "circle.toml"),
         "--model", str(model), "--write", str(tuned)],
        cwd=ROOT, capture_output=True, text=True, timeout=1200, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr[-2000:]
    lab = start_lab(tmp_path, extra=extra)
    try:
        flight = fly(lab, tmp_path, "cfo-mcpcc", f"circle, tuned for {vehicle}",
                     mission=tuned, model=None)  # fmt: skip
    finally:
        stop_lab(lab)
    assert flight.completed, flight.output[-3000:]
    assert "meets the margins" in flight.output  # the flight's own check, on its stream
    assert flight.rmse <= bound, flight.rmse


def test_lab_check_measures_the_mocaps_delay_on_px4(tmp_path):
    """PX4 SITL cannot be picked up and turned: lab-check listens on PX4's second link
    (``--no-forward``) while groundctl identify hovers the vehicle with its roll and pitch
    excitation, the mocap 45 ms late (px4-lab --mocap-latency 45, the default 5 + 40). The
    delay it measures from the motion is that, within 10 ms; it never arms."""
    from tests.interop.conftest import start_lab, stop_lab

    lab = start_lab(tmp_path, extra=("--mocap-latency", "45"))
    try:
        identify = subprocess.Popen(
            [sys.executable, "-m", "groundctl.cli", "identify", "--connect", lab.connect,
             "--mocap", lab.mocap, "--out", str(tmp_path / "v.toml"), "--log-dir",
             str(tmp_path / "logs")],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        assert identify.stdout is not None
        lines = []
        for line in identify.stdout:  # until it flies its excitation
            lines.append(line)
            if "offboard → mission" in line:
                break
        result = subprocess.run(
            [sys.executable, "-m", "groundctl.cli", "lab-check", "--connect",
             "udpin://127.0.0.1:14550", "--mocap", lab.mocap, "--no-forward", "--still", "1",
             "--turn", "40"],
            cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
        )  # fmt: skip
        rest, _ = identify.communicate(timeout=600)
    finally:
        stop_lab(lab)
    out = result.stdout
    assert identify.returncode == 0, "".join(lines) + rest[-3000:]
    found = re.search(r"the mocap shows a motion (\d+) ms after PX4's own attitude", out)
    assert found is not None, out + result.stderr[-2000:]
    assert abs(int(found.group(1)) - 45) <= 10, out
