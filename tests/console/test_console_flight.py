"""The console against a real sim-bridge in loopback (MAVLink over UDP through MAVSDK,
mocap over NatNet), driven by keys through Textual's Pilot, headless at 80×24."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from rich.text import Text
from textual.pilot import Pilot
from textual.widgets import DataTable, Input, OptionList, RichLog, Static
from textual_plot import PlotWidget

from groundctl.console.app import ConsoleApp
from groundctl.console.process import RuntimeProcess
from groundctl.console.status import HEARTBEAT_TIMEOUT

pytestmark = pytest.mark.timeout(240)

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def console(tmp_path: Path) -> ConsoleApp:
    runtime = RuntimeProcess(
        "udpin://127.0.0.1:14540", "natnet://127.0.0.1", tmp_path / "logs",
        sim_vehicle="standard",
    )  # fmt: skip
    runtime.start()
    return ConsoleApp(runtime, MISSIONS, auto_connect=False, refresh_s=0.1)


def banner(app: ConsoleApp) -> str:
    return str(app.query_one("#banner", Static).content)


def log_text(app: ConsoleApp) -> str:
    return "\n".join(line.text for line in app.query_one("#log", RichLog).lines)


async def until(pilot: Pilot[Any], what: Callable[[], bool], timeout: float, said: str) -> float:
    """Poll the screen until ``what`` holds; the time it took."""
    began = time.monotonic()
    while not what():
        if time.monotonic() - began > timeout:
            app = pilot.app
            raise AssertionError(
                f"{said} not within {timeout:g} s; banner {banner(app)!r}\n{log_text(app)}"  # type: ignore[arg-type]
            )
        await pilot.pause(0.1)
    return time.monotonic() - began


async def connect_ready(pilot: Pilot[Any], app: ConsoleApp) -> None:
    assert banner(app).startswith(" NOT READY ")
    await pilot.press("c")
    await until(pilot, lambda: banner(app).startswith(" READY "), 60, "READY")


async def pick_mission(pilot: Pilot[Any], app: ConsoleApp, stem: str) -> None:
    await pilot.press("m")
    await pilot.pause()
    index = next(i for i, e in enumerate(app.entries) if e.path.stem == stem)
    picker = app.screen.query_one(OptionList)
    picker.highlighted = index
    await pilot.pause()
    assert stem in str(app.screen.query_one("#details", Static).content)
    await pilot.press("enter")
    await pilot.pause()
    assert app.mission is not None and app.mission.name == stem


def actual_line(app: ConsoleApp) -> Any:
    datasets = app.query_one("#track", PlotWidget)._datasets
    assert len(datasets) == 2, "setpoint and actual"
    return datasets[1].y.copy()


async def test_connect_arm_fly_abort_land(tmp_path: Path) -> None:
    app = console(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        await connect_ready(pilot, app)
        await pick_mission(pilot, app, "circle")
        await pilot.press("a")
        await until(pilot, lambda: banner(app).startswith(" ARMED "), 10, "ARMED")
        await pilot.press("s")
        await until(pilot, lambda: banner(app).startswith(" OFFBOARD "), 15, "OFFBOARD")
        await until(pilot, lambda: len(app.query_one("#track", PlotWidget)._datasets) == 2,
                    5, "plots")  # fmt: skip
        await pilot.pause(2.0)
        before = actual_line(app)
        await pilot.pause(1.5)
        after = actual_line(app)
        assert len(after) != len(before) or (after != before).any(), "the plot did not move"
        assert "LOOP" in str(app.query_one("#health", Static).content)
        seen: set[str] = set()

        def landed() -> bool:
            seen.add(banner(app).split()[0])
            view = app.last_view
            return view is not None and not view.telemetry.armed and "metrics:" in log_text(app)

        await pilot.press("x")
        await until(pilot, landed, 40, "landed and disarmed with metrics")
        assert "HOLD" in seen and "LANDING" in seen
        assert banner(app).startswith((" READY ", " NOT READY "))
        text = log_text(app)
        assert "hold: accepted" in text and "land: accepted" in text
        assert "flight ABORTED: operator abort: log " in text and "metrics: RMSE" in text
        folders = [p for p in (tmp_path / "logs").iterdir() if p.is_dir()]
        assert "Traceback" not in (tmp_path / "logs" / "console-runtime.log").read_text()
        assert len(folders) == 1 and (folders[0] / "metrics.json").exists()
        assert app.last_view is not None  # the log folder is named (the screen wraps it)
        assert any(str(folders[0]) in said for _, said in app.last_view.events)


async def set_param(pilot: Pilot[Any], app: ConsoleApp, text: str) -> str:
    field = app.screen.query_one("#param-input", Input)
    field.value = text  # typed at once: Pilot takes up to 1 s a key with the sim running
    status = app.screen.query_one("#param-status", Static)
    before = str(status.content)
    await pilot.press("enter")
    await until(pilot, lambda: str(status.content) != before, 10, f"answer to {text}")
    return str(status.content)


async def test_parameters_then_kill_needs_the_second_press(tmp_path: Path) -> None:
    app = console(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        await connect_ready(pilot, app)
        await pilot.press("p")
        table = app.screen.query_one(DataTable)
        await until(pilot, lambda: table.row_count > 50, 10, "the parameter list")
        assert table.get_row("MC_ROLLRATE_P")[1] == "0.15"
        assert "outside [0, 0.6]" in await set_param(pilot, app, "MC_ROLLRATE_P=0.9")
        assert "no such parameter" in await set_param(pilot, app, "MC_ROLLRATE_X=1")
        assert "accepted" in await set_param(pilot, app, "mc_rollrate_p=0.16")
        await until(pilot, lambda: table.get_row("MC_ROLLRATE_P")[1] == "0.16", 10,
                    "the new value read back")  # fmt: skip
        await pilot.press("escape")
        await pilot.press("a")
        await until(pilot, lambda: banner(app).startswith(" ARMED "), 10, "ARMED")
        await pilot.press("t")
        await until(pilot, lambda: app.last_view is not None and app.last_view.telemetry.in_air,
                    15, "in the air")  # fmt: skip
        pressed = time.monotonic()
        await pilot.press("ctrl+k")
        if time.monotonic() - pressed < 0.9:  # Pilot may wait out the window for the screen
            assert "KILL ARMED" in banner(app)
        await until(pilot, lambda: "kill armed: press ctrl+k again" in log_text(app), 2,
                    "the kill gesture's warning")  # fmt: skip
        await pilot.pause(1.5)  # the window passes: nothing was sent
        assert app.last_view is not None and app.last_view.telemetry.armed
        assert "force disarm" not in log_text(app).replace("to force-disarm", "")
        # Pilot waits up to 1 s for an idle CPU after each key (never, with the flight
        # threads running): post the two key events back to back, as a quick operator would
        app.simulate_key("ctrl+k")
        app.simulate_key("ctrl+k")
        await until(pilot, lambda: "kill (force disarm): accepted" in log_text(app), 5, "ACK")
        await until(pilot, lambda: not app.last_view.telemetry.armed, 3, "disarmed")  # type: ignore[union-attr]


def spans_in(text: Text, colour: str) -> str:
    return " ".join(text.plain[s.start : s.end] for s in text.spans if str(s.style) == colour)


async def test_mocap_loss_then_comm_loss(tmp_path: Path) -> None:
    app = console(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        await connect_ready(pilot, app)
        await pick_mission(pilot, app, "circle")
        await pilot.press("s")
        await until(pilot, lambda: banner(app).startswith(" OFFBOARD "), 15, "OFFBOARD")
        await pilot.pause(3.0)
        await pilot.press("d")  # the sim panel: k stops the NatNet stream
        await pilot.pause()
        await pilot.press("k")

        def mocap_red() -> bool:
            health = app.query_one("#health", Static).content
            assert isinstance(health, Text)
            return "stale" in spans_in(health, "red")

        await until(pilot, mocap_red, 2, "mocap health red")
        await until(pilot, lambda: banner(app).startswith(" FAILSAFE  mocap stale"), 2,
                    "FAILSAFE")  # fmt: skip
        await until(pilot, lambda: "GUARD: mocap stale" in log_text(app), 2, "guard event")
        await until(pilot, lambda: not app.last_view.telemetry.armed, 30, "down and disarmed")  # type: ignore[union-attr]
        worst = 0.0

        def drawn() -> bool:  # the flight's last work, its plots, done
            nonlocal worst
            worst = max(worst, app.last_view.heartbeat_age)  # type: ignore[union-attr]
            return any((tmp_path / "logs").rglob("f_hat.png"))

        await until(pilot, drawn, 30, "the flight's plots")
        # the link never looked down while it was up: drawn on the flight's event loop, the
        # plots held the heartbeats back (1.7 s idle, 6.3 s with three test workers on the
        # two cores); on a thread the age stays under 1 s idle
        assert worst < HEARTBEAT_TIMEOUT
        await pilot.press("escape")
        assert app.runtime is not None and app.last_view is not None
        # 1 Hz heartbeats still arriving (judged by one coming, not by a margin on a clock)
        await until(pilot, lambda: app.last_view.heartbeat_age < 0.5, 5, "a heartbeat")  # type: ignore[union-attr]
        assert not banner(app).startswith(" COMM LOST ")
        app.runtime.stop_sim()
        await until(pilot, lambda: banner(app).startswith(" COMM LOST "),
                    HEARTBEAT_TIMEOUT + 2.0, "COMM LOST")  # fmt: skip
        # Not before the timeout: the last heartbeat came up to 1 s before the stop, so
        # the bound is on the age of the last heartbeat, not on the time since the stop.
        assert app.last_view.heartbeat_age > HEARTBEAT_TIMEOUT
        health = app.query_one("#health", Static).content
        assert isinstance(health, Text) and "down" in spans_in(health, "red")


HOP = """
[mission]
name = "hop"
description = "take off to 0.8 m, hover 3 s, land"
[vehicle]
preset = "standard"
[controller]
name = "cfo-mcpcc"
rate_hz = 100.0
[controller.gains]
why = "circle.toml's"
k_v = [2.0, 2.0, 2.0]
observer_omega = [1.0, 1.0, 1.0]
[[segment]]
type = "takeoff"
altitude = 0.8
speed = 0.5
[[segment]]
type = "hover"
duration = 3.0
[[segment]]
type = "land"
speed = 0.4
"""


def test_scripted_console_flies_saves_the_screen_and_quits(tmp_path: Path) -> None:
    """``groundctl console`` as a process, as ``make screenshot`` runs it."""
    import subprocess
    import sys

    mission = tmp_path / "hop.toml"
    mission.write_text(HOP)
    shot = tmp_path / "shot.svg"
    result = subprocess.run(
        [sys.executable, "-m", "groundctl.cli", "console", "--sim", "--headless",
         "--fly", str(mission), "--screenshot", str(shot), "--screenshot-at", "3",
         "--quit-after-flight", "--log-dir", str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=180, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert "hop with cfo-mcpcc: completed; log " in result.stdout
    screen = shot.read_text()
    assert "OFFBOARD" in screen and "hop" in screen
    (folder,) = [p for p in (tmp_path / "logs").iterdir() if p.is_dir()]
    assert (folder / "metrics.json").exists()


def test_console_refuses_bad_arguments_before_starting(tmp_path: Path) -> None:
    from groundctl.cli import main

    broken = tmp_path / "broken.toml"
    broken.write_text(HOP.replace("altitude = 0.8", 'altitude = "high"'))
    assert main(["console", "--sim", "--connect", "udpin://127.0.0.1:14540"]) == 2
    assert main(["console", "--sim", "--fly", str(broken)]) == 2
