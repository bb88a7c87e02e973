"""The main screen, landed and flying, as SVG snapshots (pytest-textual-snapshot):
the app draws a frozen view (fixed clock, fixed data), so the picture is exact. After
a deliberate change of the screen: ``pytest tests/console --snapshot-update``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from textual.widgets import OptionList, Static
from textual_plot import PlotWidget

from groundctl.console.app import ConsoleApp, find_missions
from groundctl.console.runtime import SERIES, FlightState, RuntimeView
from groundctl.link.vehicle import TelemetrySnapshot
from groundctl.mission.schema import load_mission
from groundctl.mocap.source import MocapStats

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
EVENTS = (
    (0.1, "starting sim-bridge (standard) in loopback"),
    (0.1, "connecting to udpin://127.0.0.1:14540, pose from mocap"),
    (2.0, "connected"),
    (3.0, "flight mode HOLD"),
)


def telemetry(**changes: Any) -> TelemetrySnapshot:
    base = TelemetrySnapshot(
        received=100.0, flight_mode="HOLD", position=np.array([0.0, 0.0, -0.02]),
        velocity=np.zeros(3), position_time=100.0, battery_voltage=16.2,
        battery_percent=100.0, armable=True, local_position_ok=True, heartbeat_time=99.7,
        messages=4321, uplink_loss=0.0,
    )  # fmt: skip
    return TelemetrySnapshot(**{**base.__dict__, **changes})


def view(**changes: Any) -> RuntimeView:
    base = dict(
        connected=True, connecting=False, sim=True, telemetry=telemetry(), heartbeat_age=0.3,
        mocap=MocapStats(6000, 120.0, 0.004, 0.0004, 0, 0, 0), tracked=True, forwarded=2500,
        forward_rate=50.0, loop_rate=0.0, loop_jitter=float("nan"), loop_overruns=0,
        flight=None, series={}, events=EVENTS, origin=0.0,
    )  # fmt: skip
    merged = {**base, **changes}
    return RuntimeView(**merged, event_count=len(merged["events"]))


def flying_series() -> dict[str, np.ndarray]:
    """12 s of the circle at 100 Hz: the vehicle 80 ms behind its reference."""
    trajectory = load_mission(MISSIONS / "circle.toml").trajectory((0.0, 0.0, 0.0))
    t = np.arange(5.0, 17.0, 0.01)
    ref = np.array([trajectory.at(float(s)).position for s in t])
    actual = np.array([trajectory.at(float(s) - 0.08).position for s in t])
    vel = np.array([trajectory.at(float(s) - 0.08).velocity for s in t])
    columns = [t, *actual.T, *ref.T, *vel.T, -0.5 + 0.05 * np.sin(t), 0.1 * np.cos(t),
               np.full_like(t, -0.2), 0.03 * np.sin(t), -0.03 * np.cos(t), np.zeros_like(t),
               np.full_like(t, 0.55)]  # fmt: skip
    return dict(zip(SERIES, columns, strict=True))


async def freeze_on(pilot: Any, frozen: RuntimeView) -> None:
    pilot.app.freeze(frozen)
    await pilot.pause()


def test_landed(snap_compare: Any) -> None:
    app = ConsoleApp(None, MISSIONS)
    assert snap_compare(app, terminal_size=(80, 24),
                        run_before=lambda pilot: freeze_on(pilot, view()))  # fmt: skip


def test_flying(snap_compare: Any) -> None:
    series = flying_series()
    last = {k: float(v[-1]) for k, v in series.items()}
    flying = view(
        telemetry=telemetry(armed=True, in_air=True, flight_mode="OFFBOARD",
                            position=np.array([last["x"], last["y"], last["z"]])),
        loop_rate=100.0, loop_jitter=0.012, loop_overruns=3, series=series,
        flight=FlightState("circle", "cfo-mcpcc", 0.0, t=17.0, duration=37.6),
        events=(*EVENTS, (4.3, "mission circle with cfo-mcpcc: arming"),
                (4.4, "arm: accepted"), (4.4, "offboard start: accepted"),
                (5.2, "flight mode OFFBOARD")),
    )  # fmt: skip
    app = ConsoleApp(None, MISSIONS)
    app.mission = load_mission(MISSIONS / "circle.toml")
    assert snap_compare(app, terminal_size=(80, 24),
                        run_before=lambda pilot: freeze_on(pilot, flying))  # fmt: skip


async def test_axis_and_units_keys_switch_the_plot_and_panel() -> None:
    app = ConsoleApp(None, MISSIONS)
    series = flying_series()
    async with app.run_test(size=(80, 24)) as pilot:
        app.freeze(view(series=series, flight=FlightState("circle", "cfo-mcpcc", 0.0)))
        await pilot.pause()
        track = app.query_one("#track", PlotWidget)
        assert [len(d.y) for d in track._datasets] == [200, 200]  # setpoint, actual
        north = track._datasets[1].y.copy()
        await pilot.press("v", "v")  # y, then altitude (up: minus NED down)
        assert "altitude m" in str(app.query_one("#track-caption", Static).content)
        assert np.allclose(track._datasets[1].y, -series["z"][::6])
        await pilot.press("v")
        assert "f̂ m/s²" in str(app.query_one("#track-caption", Static).content)
        assert len(track._datasets) == 3
        await pilot.press("v", "u")  # back to north, in cm
        assert np.allclose(track._datasets[1].y, 100 * north)
        assert "pos cm" in str(app.query_one("#state", Static).content)


def test_the_picker_lists_every_shipped_mission_and_no_vehicle_or_campaign_file() -> None:
    entries = find_missions(MISSIONS)
    assert [e.error for e in entries if e.error] == []
    names = {e.path.relative_to(MISSIONS).as_posix() for e in entries}
    assert {"circle.toml", "circle-wind.toml", "paper/wind-path.toml"} <= names
    assert not any(n.startswith(("vehicles/", "campaigns/")) for n in names)


async def test_mission_picker_shows_the_schedule_and_refuses_a_broken_file(
    tmp_path: Path,
) -> None:
    (tmp_path / "circle-wind.toml").write_text((MISSIONS / "circle-wind.toml").read_text())
    (tmp_path / "broken.toml").write_text("[mission]\nname = 3\n")
    app = ConsoleApp(None, tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        app.freeze(view())
        await pilot.press("m")
        options = app.screen.query_one(OptionList)
        assert [str(options.get_option_at_index(i).prompt) for i in range(2)] == [
            "broken (broken)", "circle-wind",
        ]  # fmt: skip
        details = str(app.screen.query_one("#details", Static).content)
        assert "does not load" in details and "broken.toml" in details
        await pilot.press("down")
        details = str(app.screen.query_one("#details", Static).content)
        assert "8.0 s  wind [-3.0, 0.0, 0.0] m/s" in details
        assert "18.0 s  payload 0.3 kg" in details
        await pilot.press("up", "enter")  # choosing the broken one keeps the last good one
        assert app.mission is not None and app.mission.name == "circle-wind"


async def test_the_vehicles_own_position_is_shown_and_judged_as_the_guard_judges_it() -> None:
    app = ConsoleApp(None, MISSIONS)
    stream = MocapStats(900, 30.0, 0.01, 0.002, 0, 0, 0)  # LOCAL_POSITION_NED at 30 Hz
    async with app.run_test(size=(80, 24)) as pilot:
        app.freeze(view(pose_source="telemetry", mocap=stream, forwarded=0, forward_rate=0.0))
        await pilot.pause()
        health = str(app.query_one("#health", Static).content)
        assert "POSE tlm ok 30Hz" in health and "MOCAP" not in health
        assert "EV —" in health  # nothing is forwarded
        assert str(app.query_one("#banner", Static).content).startswith(" READY ")
        # the same 30 Hz stream as mocap is outside the mocap window [60, 1000] Hz
        app.freeze(view(mocap=stream))
        await pilot.pause()
        assert "MOCAP rate 30 Hz outside [60, 1000]" in str(
            app.query_one("#health", Static).content
        )
        stale = MocapStats(900, 30.0, 0.5, 0.002, 0, 0, 0)
        app.freeze(view(pose_source="telemetry", mocap=stale, forwarded=0))
        await pilot.pause()
        banner = str(app.query_one("#banner", Static).content)
        assert banner.startswith(" NOT READY ") and "telemetry pose stale (500 ms old)" in banner
