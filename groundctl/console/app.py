"""``groundctl console``: the operator's screen (Textual). It draws what the flight
runtime reports, five times a second, and turns keys into its commands; the flight
itself runs in a process of its own (:class:`~groundctl.console.process.RuntimeProcess`)."""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.screen import ModalScreen, Screen
from textual.timer import Timer
from textual.widgets import DataTable, Input, OptionList, RichLog, Static
from textual.widgets.option_list import Option
from textual_plot import HiResMode, PlotWidget

from groundctl.console.process import RuntimeProcess
from groundctl.console.runtime import RuntimeView
from groundctl.console.status import (
    FAN_LEVELS,
    GUST,
    PAYLOAD,
    Banner,
    KillGesture,
    Level,
    VehicleStatus,
    disturbance,
    fan_level,
    flight_status,
    link_health,
    mocap_health,
    parse_param_assignment,
)
from groundctl.control.registry import CONTROLLERS
from groundctl.control.rotations import euler_from_quat
from groundctl.mission.schema import GuardLimits, Mission, MissionError, load_mission

COLOURS = {Level.OK: "green", Level.WARN: "yellow", Level.BAD: "red", Level.OFF: "grey50"}
BANNER_STYLES = {
    Level.OK: "bold black on green",
    Level.WARN: "bold black on yellow",
    Level.BAD: "bold white on red",
    Level.OFF: "bold white on grey30",
}
PLOT_AXES = (("x", "north"), ("y", "east"), ("z", "altitude"), ("f", "f̂"))
"""What the main plot shows, in the order ``v`` steps through them."""
TALL = 34
"""Rows from which the f̂ plot is shown as well, under the main one."""
UNITS = ("m", "cm")
PLOT_POINTS = 200
"""Samples per plotted line (the rest are skipped: a plot is about 100 pixels wide)."""
KEYS = (
    "[b]c[/]onnect [b]a[/]rm/disarm [b]t[/]akeoff [b]l[/]and [b]h[/]old "
    "[b]m[/]ission c[b]o[/]ntroller [b]s[/]tart [b]x[/] abort\n"
    "[b reverse] ctrl+k ×2 KILL [/] [b]p[/]arams [b]d[/]isturb [b]v[/] axis [b]u[/]nits "
    "[b]q[/]uit"
)


@dataclass(frozen=True)
class ConsoleScript:
    """What ``groundctl console`` does by itself (scripted demos, screenshots, the
    jitter measurement): fly a mission once READY, save the screen, quit after."""

    fly: Mission | None = None
    controller: str | None = None
    screenshot: Path | None = None
    screenshot_at: float = 20.0
    """s of mission time."""
    quit_after_flight: bool = False


@dataclass(frozen=True)
class MissionEntry:
    path: Path
    mission: Mission | None
    error: str | None = None


NOT_MISSIONS = ("vehicles", "campaigns")
"""Folders of ``missions/`` whose files are another format (vehicle and campaign files)."""


def find_missions(folder: Path) -> list[MissionEntry]:
    """Every ``*.toml`` under ``folder`` that flies (bench-only stand experiments, vehicle
    and campaign files are left out); a file that does not load is listed with its error."""
    entries = []
    for path in sorted(folder.rglob("*.toml")):
        if set(NOT_MISSIONS) & set(path.relative_to(folder).parts[:-1]):
            continue
        try:
            mission = load_mission(path)
        except MissionError as err:
            entries.append(MissionEntry(path, None, str(err)))
            continue
        if mission.bench.get("scenario", {}).get("kind") == "inner":
            continue
        entries.append(MissionEntry(path, mission))
    return entries


def mission_summary(entry: MissionEntry) -> str:
    if entry.mission is None:
        return f"[red]does not load[/]\n{entry.error}"
    m = entry.mission
    lines = [f"[b]{m.name}[/]  ({entry.path})", m.description, ""]
    lines.append(f"controller {m.controller}, {m.rate_hz or 'registered'} Hz")
    lines.append(f"duration {m.trajectory().duration:.1f} s, vehicle {m.vehicle}")
    if m.disturbances:
        lines.append("disturbances (sim only):")
        lines += [f"  {d.at:5.1f} s  {d.summary}" for d in m.disturbances]
    else:
        lines.append("no disturbances")
    return "\n".join(lines)


def _fmt(values: Any, scale: float = 1.0, digits: int = 2) -> str:
    return " ".join(f"{v * scale:+6.{digits}f}" if math.isfinite(v) else "   —  " for v in values)


def _limits(lines: list[np.ndarray], least: float) -> tuple[float, float]:
    """y limits that hold every line with a margin, at least ``least`` apart."""
    values = np.concatenate(lines)
    values = values[np.isfinite(values)]
    if not len(values):
        return 0.0, least
    low, high = float(values.min()), float(values.max())
    middle, half = (low + high) / 2, max(high - low, least) * 0.55
    return middle - half, middle + half


def pose_health(view: RuntimeView, guard: GuardLimits) -> tuple[Level, str]:
    """The pose source judged as the guard judges it: the telemetry stream against
    its own rate window, mocap against the mocap window."""
    window = guard.telemetry_rate_window if view.pose_source == "telemetry" else None
    return mocap_health(view.mocap, window or guard.mocap_rate_window, guard.mocap_timeout,
                        view.tracked)  # fmt: skip


def banner_of(view: RuntimeView, guard: GuardLimits) -> Banner:
    t = view.telemetry
    mocap = None
    if view.connected and view.mocap is not None:
        mocap = pose_health(view, guard)
    flight = view.flight
    status = VehicleStatus(
        connected=view.connected,
        heartbeat_age=view.heartbeat_age,
        armed=t.armed,
        in_air=t.in_air,
        flight_mode=t.flight_mode,
        armable=t.armable,
        local_position_ok=t.local_position_ok,
        failsafe=flight.failsafe if flight is not None and flight.result is None else None,
        yielded=flight.yielded if flight is not None else None,
        gates=flight.gates if flight is not None and flight.phase == "preflight" else (),
    )
    if not view.connected and view.connecting:
        return Banner("NOT READY", "connecting…", Level.WARN)
    pose_name = "telemetry pose" if view.pose_source == "telemetry" else "mocap"
    return flight_status(status, mocap, pose_name)


def health_text(view: RuntimeView, guard: GuardLimits) -> Text:
    """Two lines: link and mocap; loop, vision forwarding, battery."""
    t = view.telemetry
    text = Text()
    if not view.connected:
        text.append("LINK ", style="bold").append("not connected", style=COLOURS[Level.OFF])
        text.append("\nLOOP idle   EV —   BAT —", style=COLOURS[Level.OFF])
        return text
    level, word = link_health(view.heartbeat_age, t.uplink_loss)
    loss = f"{t.uplink_loss:.1%}" if math.isfinite(t.uplink_loss) else "—"
    hb = f"{view.heartbeat_age:.1f}s" if math.isfinite(view.heartbeat_age) else "—"
    text.append("LINK ", style="bold").append(
        f"{word} hb {hb} {t.messages} msgs loss {loss}", style=COLOURS[level]
    )
    text.append("  │ ")
    label = "POSE tlm " if view.pose_source == "telemetry" else "MOCAP "
    if view.mocap is None:
        text.append(label, style="bold").append("—", style=COLOURS[Level.OFF])
    else:
        m = view.mocap
        level, word = pose_health(view, guard)
        age = f"{m.age * 1e3:.0f}ms" if math.isfinite(m.age) else "—"
        text.append(label, style="bold").append(
            f"{word if level is not Level.OK else 'ok'} {m.rate_hz:.0f}Hz age {age} "
            f"jit {m.jitter * 1e3:.1f}ms drop {m.dropouts}",
            style=COLOURS[level],
        )
    text.append("\n")
    if view.loop_rate > 0:
        late_level = Level.OK if view.loop_jitter < guard.late_loop / 2 else Level.WARN
        text.append("LOOP ", style="bold").append(
            f"{view.loop_rate:.0f}Hz p99 late {view.loop_jitter * 1e3:.0f}ms "
            f"overruns {view.loop_overruns}",
            style=COLOURS[late_level],
        )
    else:
        text.append("LOOP ", style="bold").append("idle", style=COLOURS[Level.OFF])
    text.append("  │ EV ", style="bold")
    if view.mocap is None or view.pose_source == "telemetry":
        text.append("—", style=COLOURS[Level.OFF])
    else:
        ev = Level.OK if view.forward_rate >= 30 else Level.BAD
        text.append(f"{view.forward_rate:.0f}Hz {view.forwarded} sent", style=COLOURS[ev])
    text.append("  │ BAT ", style="bold")
    if math.isfinite(t.battery_voltage):
        text.append(f"{t.battery_voltage:.1f}V {t.battery_percent:.0f}%")
    else:
        text.append("—", style=COLOURS[Level.OFF])
    return text


def state_text(view: RuntimeView, unit: str) -> Text:
    """Position, velocity, attitude, thrust, reference, error and f̂ (NED)."""
    s = view.series
    scale = 100.0 if unit == "cm" else 1.0
    text = Text()
    flight = view.flight
    if flight is not None:
        text.append(f"{flight.mission} · {flight.controller}\n", style="bold")
        text.append(f"t {flight.t:5.1f} / {flight.duration:5.1f} s\n")
    else:
        text.append("no mission flown yet\n", style="bold")
        text.append("m: pick a mission\n")
    if s and len(s["t"]):
        last = {k: float(v[-1]) for k, v in s.items()}
        pos = [last["x"], last["y"], last["z"]]
        ref = [last["x_ref"], last["y_ref"], last["z_ref"]]
        vel = [last["vx"], last["vy"], last["vz"]]
        att = [math.degrees(last[k]) for k in ("roll", "pitch", "yaw")]
        f_hat = [last["f_x"], last["f_y"], last["f_z"]]
        thrust = last["thrust"]
    else:
        t = view.telemetry
        pos, vel = list(t.position), list(t.velocity)
        ref = [math.nan] * 3
        att = [math.degrees(a) for a in euler_from_quat(t.attitude)]
        f_hat, thrust = [math.nan] * 3, math.nan
    error = [p - r for p, r in zip(pos, ref, strict=True)]
    text.append(f"        {'N':>6} {'E':>6} {'D':>6}\n", style="dim")
    text.append(f"pos {unit:<3} {_fmt(pos, scale)}\n")
    text.append(f"ref {unit:<3} {_fmt(ref, scale)}\n")
    text.append(f"err {unit:<3} ", style="bold").append(f"{_fmt(error, scale)}\n", style="bold")
    text.append(f"vel {unit}/s{'' if unit == 'cm' else ' '}{_fmt(vel, scale)}\n")
    text.append(f"att °   {_fmt(att, 1.0, 1)}\n")
    text.append(f"f̂ m/s²  {_fmt(f_hat)}\n")
    text.append(f"thrust  {thrust:6.3f}" if math.isfinite(thrust) else "thrust     —")
    return text


class PickerScreen(ModalScreen[str | None]):
    """A list to choose from, with the highlighted item's details beside it."""

    BINDINGS: ClassVar[list[BindingType]] = [("escape", "dismiss(None)", "Cancel")]

    def __init__(self, title: str, items: list[tuple[str, str, str]]) -> None:
        super().__init__()
        self.heading = title
        self.items = items  # (id, label, details)

    def compose(self) -> ComposeResult:
        with Vertical(id="picker"):
            yield Static(f"[b]{self.heading}[/]  enter: choose, esc: cancel")
            with Horizontal():
                yield OptionList(*(Option(label, id=key) for key, label, _ in self.items))
                yield Static(self.items[0][2] if self.items else "", id="details")

    def on_option_list_option_highlighted(self, event: OptionList.OptionHighlighted) -> None:
        details = {key: text for key, _, text in self.items}
        self.query_one("#details", Static).update(details.get(event.option.id or "", ""))

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(event.option.id)


class ParamScreen(ModalScreen[None]):
    """The vehicle's parameters; ``NAME=VALUE`` + enter sets one after validation."""

    BINDINGS: ClassVar[list[BindingType]] = [("escape", "dismiss(None)", "Close")]

    def __init__(self, runtime: RuntimeProcess) -> None:
        super().__init__()
        self.runtime = runtime
        self.known: dict[str, tuple[float, bool]] = {}

    def compose(self) -> ComposeResult:
        with Vertical(id="params"):
            yield Static("[b]Parameters[/]  NAME=VALUE + enter sets; esc closes", id="param-head")
            yield DataTable(id="param-table")
            yield Input(placeholder="e.g. MC_ROLLRATE_P=0.15", id="param-input")
            yield Static("", id="param-status")

    async def on_mount(self) -> None:
        table = self.query_one(DataTable)
        table.add_columns("name", "value", "type")
        self.query_one(Input).focus()
        await self.reload()

    async def reload(self, said: str = "") -> None:
        status = self.query_one("#param-status", Static)
        try:
            self.known = await asyncio.wrap_future(self.runtime.params())
        except Exception as err:
            status.update(f"[red]could not read parameters: {err}[/]")
            return
        table = self.query_one(DataTable)
        table.clear()
        for name, (value, integer) in self.known.items():
            table.add_row(name, f"{int(value)}" if integer else f"{value:g}",
                          "int" if integer else "float", key=name)  # fmt: skip
        status.update(f"{said}{len(self.known)} parameters read from the vehicle")

    async def on_input_submitted(self, event: Input.Submitted) -> None:
        from labspec.px4_params import PX4_PARAMS  # PX4's documented ranges

        status = self.query_one("#param-status", Static)
        ranges = {p.name: (p.minimum, p.maximum) for p in PX4_PARAMS}
        try:
            name, value, integer = parse_param_assignment(event.value, self.known, ranges)
        except ValueError as err:
            status.update(f"[red]{err}[/]")
            return
        result = await asyncio.wrap_future(self.runtime.set_param(name, value, integer))
        status.update(f"[{'green' if result.ok else 'red'}]{result}[/]")
        if result.ok:
            event.input.value = ""
            await self.reload(f"[green]{result}[/]; ")


class SimScreen(ModalScreen[None]):
    """Change the simulated world while flying: wind, fan, gusts, payload, mocap."""

    BINDINGS: ClassVar[list[BindingType]] = [
        ("escape", "dismiss(None)", "Close"),
        *((str(level), f"fan({level})", f"Fan {level}") for level in range(len(FAN_LEVELS))),
        ("w", "wind(1, 0)", "Wind +N"),
        ("W", "wind(-1, 0)", "Wind -N"),
        ("e", "wind(0, 1)", "Wind +E"),
        ("E", "wind(0, -1)", "Wind -E"),
        ("n", "calm", "No wind"),
        ("g", "gust", "Gust"),
        ("p", "payload", "Payload"),
        ("k", "mocap", "Mocap on/off"),
    ]

    def __init__(self, app_state: ConsoleApp, runtime: RuntimeProcess) -> None:
        super().__init__()
        self.console = app_state
        self.runtime = runtime

    def compose(self) -> ComposeResult:
        yield Static("", id="sim-panel")

    def on_mount(self) -> None:
        self.redraw()

    def redraw(self) -> None:
        c = self.console
        lines = [
            "[b]Simulated world[/] (sim-bridge SIM_* parameters; esc closes)",
            "",
            f"wind        {c.wind[0]:+.0f} N, {c.wind[1]:+.0f} E m/s (where the air goes)   "
            "w/W ±1 N, e/E ±1 E, n calm",
            f"fan         level {c.fan} ({FAN_LEVELS[c.fan]:g} m/s)   0 1 2 3",
            f"gust        g: {GUST[0]:g} m/s from the north for {GUST[1]:g} s",
            f"payload     {'attached' if c.payload else 'none'}   p: attach "
            f"{PAYLOAD[0]:g} kg on {PAYLOAD[1]:g} m / release",
            f"mocap       {'streaming' if c.mocap_on else 'STOPPED'}   k: toggle (camera loss)",
        ]
        self.query_one("#sim-panel", Static).update("\n".join(lines))

    def _apply(self, fields: dict[str, Any]) -> None:
        try:
            change = disturbance(fields)
        except MissionError as err:
            self.console.runtime_say(f"sim panel: {err}")
            return
        self.runtime.apply(change)
        self.redraw()

    def action_fan(self, level: int) -> None:
        self.console.fan = level
        self.runtime.apply(fan_level(self.console.fan))
        self.redraw()

    def action_wind(self, north: int, east: int) -> None:
        c = self.console
        c.wind = (c.wind[0] + north, c.wind[1] + east)
        self._apply({"wind": [float(c.wind[0]), float(c.wind[1]), 0.0]})

    def action_calm(self) -> None:
        self.console.wind = (0, 0)
        self._apply({"wind": [0.0, 0.0, 0.0]})

    def action_gust(self) -> None:
        c = self.console
        try:
            gust = disturbance({"wind": [c.wind[0] - GUST[0], float(c.wind[1]), 0.0]})
        except MissionError as err:
            c.runtime_say(f"sim panel: {err}")
            return
        back = disturbance({"wind": [float(c.wind[0]), float(c.wind[1]), 0.0]})
        self.runtime.gust(gust, back, GUST[1])
        self.redraw()

    def action_payload(self) -> None:
        c = self.console
        c.payload = not c.payload
        mass = PAYLOAD[0] if c.payload else 0.0
        self._apply({"payload_length": PAYLOAD[1], "payload_mass": mass})

    def action_mocap(self) -> None:
        c = self.console
        c.mocap_on = not c.mocap_on
        self.runtime.set_param("SIM_MOCAP_ON", 1 if c.mocap_on else 0, True)
        self.redraw()


class ConsoleApp(App[None]):
    """The operator console. Start ``runtime`` (:meth:`RuntimeProcess.start`) before
    running the app: a process spawned under Textual would inherit its captured stdout."""

    TITLE = "groundctl"
    CSS = """
    Screen { layout: vertical; }
    #banner { height: 1; }
    #health { height: 2; }
    #main { height: 1fr; }
    #state { width: 31; padding: 0 1; }
    #plots { width: 1fr; }
    PlotWidget { height: 1fr; }
    .caption { height: 1; }
    #log { height: 5; border-top: solid $primary-darken-2; }
    #keys { height: 2; background: $boost; }
    #picker, #params { width: 90%; height: 80%; border: round $primary; background: $surface; }
    #picker OptionList { width: 40%; }
    #details { width: 60%; padding: 0 1; }
    #sim-panel { width: 80%; height: auto; border: round $primary; background: $surface;
                 padding: 1 2; }
    PickerScreen, ParamScreen, SimScreen { align: center middle; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "connect", "Connect"),
        Binding("a", "arm", "Arm/Disarm"),
        Binding("t", "command('takeoff')", "Takeoff"),
        Binding("l", "command('land')", "Land"),
        Binding("h", "command('hold')", "Hold"),
        Binding("m", "pick_mission", "Mission"),
        Binding("o", "pick_controller", "Controller"),
        Binding("s", "start", "Start"),
        Binding("x", "abort", "Abort"),
        Binding("ctrl+k", "kill", "KILL ×2", priority=True),
        Binding("p", "params", "Params"),
        Binding("d", "sim", "Disturb"),
        Binding("v", "axis", "Axis"),
        Binding("u", "units", "Units"),
        Binding("q", "quit_console", "Quit"),
    ]

    def __init__(
        self,
        runtime: RuntimeProcess | None,
        missions_dir: Path = Path("missions"),
        auto_connect: bool = True,
        refresh_s: float = 0.2,
        script: ConsoleScript | None = None,
    ) -> None:
        super().__init__()
        self.script = script or ConsoleScript()
        self.script_started = False
        self.screenshot_taken = False
        self.runtime = runtime
        self.missions_dir = missions_dir
        self.auto_connect = auto_connect
        self.refresh_s = refresh_s
        self.entries = find_missions(missions_dir) if missions_dir.is_dir() else []
        flyable = [e.mission for e in self.entries if e.mission is not None]
        self.mission: Mission | None = next(
            (m for m in flyable if m.name == "circle-wind"), flyable[0] if flyable else None
        )
        self.controller = self.mission.controller if self.mission else "cfo-mcpcc"
        self.guard = self.mission.guard if self.mission else GuardLimits()
        self.kill_gesture = KillGesture()
        self.quit_gesture = KillGesture(2.0)
        self.axis = 0
        self.unit = 0
        self.shown_events = 0
        self.frozen = False
        self.refresh_timer: Timer | None = None
        self.last_view: RuntimeView | None = None
        self.wind = (0, 0)
        self.fan = 0
        self.payload = False
        self.mocap_on = True

    def compose(self) -> ComposeResult:
        yield Static("", id="banner")
        yield Static("", id="health")
        with Horizontal(id="main"):
            yield Static("", id="state")
            with Vertical(id="plots"):
                yield Static("", id="track-caption", classes="caption")
                yield PlotWidget(id="track", allow_pan_and_zoom=False)
                yield Static("", id="fhat-caption", classes="caption")
                yield PlotWidget(id="fhat", allow_pan_and_zoom=False)
        yield RichLog(id="log", wrap=True, markup=False, max_lines=500)
        yield Static(KEYS, id="keys")

    def on_mount(self) -> None:
        for plot in self.query(PlotWidget):
            plot.margin_top = 0
        if self.runtime is not None:
            self.refresh_timer = self.set_interval(self.refresh_s, self.tick, name="refresh")
            if self.auto_connect:
                self.runtime.connect()
            self.tick()

    # -- drawing ---------------------------------------------------------------------------
    def tick(self) -> None:
        if not self.frozen and self.runtime is not None:
            self.show(self.runtime.view())
            self.follow_script()

    def follow_script(self) -> None:
        """``--fly``: start the mission once READY; ``--screenshot``: save the screen at
        its mission time; ``--quit-after-flight``: leave once the flight has ended."""
        view, script, runtime = self.last_view, self.script, self.runtime
        if view is None or runtime is None:
            return
        if script.fly is not None and not self.script_started:
            if banner_of(view, self.guard).state == "READY":
                self.mission, self.guard = script.fly, script.fly.guard
                self.controller = script.controller or script.fly.controller
                self.script_started = runtime.start_mission(self.mission, self.controller)
            return
        flight = view.flight
        due = flight is not None and (flight.t >= script.screenshot_at or flight.result is not None)
        if script.screenshot is not None and not self.screenshot_taken and due:
            self.save_screenshot(script.screenshot.name, str(script.screenshot.parent))
            self.screenshot_taken = True
            self.runtime_say(f"screenshot saved: {script.screenshot}")
        if script.quit_after_flight and flight is not None and flight.result is not None:
            self.exit()

    def freeze(self, view: RuntimeView) -> None:
        """Stop following the runtime and draw ``view`` (snapshots, screenshots)."""
        self.frozen = True
        self.show(view)

    def _main(self) -> Screen[Any] | None:
        """The main screen (under any picker), or None while the app is closing."""
        try:
            main = self.screen_stack[0]
            main.query_one("#banner", Static)
        except (IndexError, NoMatches):
            return None
        return main

    def show(self, view: RuntimeView) -> None:
        self.last_view = view
        main = self._main()
        if main is None:
            return
        banner = banner_of(view, self.guard)
        what = f"{self.mission.name if self.mission else '—'} · {self.controller}"
        if view.sim:
            what += " · sim"
        left = f" {banner.state} "
        detail = f" {banner.detail}"
        width = max(20, self.size.width)
        right = f"{what} "
        space = max(1, width - len(left) - len(detail) - len(right))
        line = Text(left, style=BANNER_STYLES[banner.level])
        line.append(detail, style=f"bold {COLOURS[banner.level]}")
        line.append(" " * space).append(right, style="dim")
        if self.kill_gesture.pending(time.monotonic()):
            line = Text(" KILL ARMED: press ctrl+k again to force-disarm ",
                        style="bold white on red")  # fmt: skip
        main.query_one("#banner", Static).update(line)
        main.query_one("#health", Static).update(health_text(view, self.guard))
        main.query_one("#state", Static).update(state_text(view, UNITS[self.unit]))
        self.draw_plots(view, main)
        log = main.query_one("#log", RichLog)
        new = min(view.event_count - self.shown_events, len(view.events))
        for when, text in view.events[len(view.events) - new :] if new > 0 else ():
            seconds = max(0.0, when - view.origin)
            stamp = f"{int(seconds // 60):02d}:{seconds % 60:04.1f}"
            style = "red" if any(w in text for w in ("GUARD", "KILL", "ERROR", "denied")) else ""
            log.write(Text(f"{stamp} {text}", style=style))
        self.shown_events = view.event_count

    def draw_plots(self, view: RuntimeView, main: Screen[Any]) -> None:
        """The main plot shows the selected axis (setpoint vs actual) or f̂; a screen
        taller than TALL rows also shows f̂ underneath all the time."""
        s = view.series
        key, name = PLOT_AXES[self.axis]
        unit = UNITS[self.unit]
        scale = 100.0 if unit == "cm" else 1.0
        track = main.query_one("#track", PlotWidget)
        fhat = main.query_one("#fhat", PlotWidget)
        fhat.display = self.size.height >= TALL
        main.query_one("#fhat-caption", Static).display = fhat.display
        if key == "f":
            caption = Text.assemble(("f̂ m/s²", "bold"), " (observer) ", ("x", "red"), " ",
                                    ("y", "green"), " ", ("z", "blue"))  # fmt: skip
        else:
            caption = Text.assemble((f"{name} {unit}", "bold"), " ", ("setpoint", "grey70"),
                                    " ", ("actual", "green"))  # fmt: skip
        caption.append("   v: axis u: units", style="dim")
        main.query_one("#track-caption", Static).update(caption)
        main.query_one("#fhat-caption", Static).update(
            Text.assemble(("f̂ m/s²", "bold"), " (observer) ", ("x", "red"), " ",
                          ("y", "green"), " ", ("z", "blue"))
        )  # fmt: skip
        track.clear()
        fhat.clear()
        if not s or len(s["t"]) < 2:
            return
        step = max(1, len(s["t"]) // PLOT_POINTS)
        s = {k: v[::step] for k, v in s.items()}
        t = s["t"]
        span = (float(t[0]), max(float(t[-1]), float(t[0]) + 1.0))

        def f_hat(plot: PlotWidget) -> None:
            lines = [s["f_x"], s["f_y"], s["f_z"]]
            for line, colour in zip(lines, ("red", "green", "blue"), strict=True):
                plot.plot(t, line, line_style=colour, hires_mode=HiResMode.BRAILLE)
            plot.set_xlimits(*span)
            plot.set_ylimits(*_limits(lines, 0.2))

        if key == "f":
            f_hat(track)
        else:
            sign = -1.0 if key == "z" else 1.0  # altitude up
            ref, actual = sign * scale * s[f"{key}_ref"], sign * scale * s[key]
            track.plot(t, ref, line_style="grey70", hires_mode=HiResMode.BRAILLE)
            track.plot(t, actual, line_style="green", hires_mode=HiResMode.BRAILLE)
            track.set_xlimits(*span)
            track.set_ylimits(*_limits([ref, actual], 0.1 * scale))
        if fhat.display:
            f_hat(fhat)

    def runtime_say(self, text: str) -> None:
        if self.runtime is not None:
            self.runtime.say(text)

    # -- actions ---------------------------------------------------------------------------
    def action_connect(self) -> None:
        if self.runtime is not None:
            self.runtime.connect()

    def action_arm(self) -> None:
        if self.runtime is None:
            return
        armed = self.last_view is not None and self.last_view.telemetry.armed
        self.runtime.command("disarm" if armed else "arm")

    def action_command(self, name: str) -> None:
        if self.runtime is not None:
            self.runtime.command(name)

    def action_kill(self) -> None:
        if self.kill_gesture.press(time.monotonic()):
            self.runtime_say("KILL: force disarm requested")
            if self.runtime is not None:
                self.runtime.kill()
        else:
            self.runtime_say("kill armed: press ctrl+k again within 1 s to force-disarm")
        if self.last_view is not None:
            self.show(self.last_view)

    def action_start(self) -> None:
        if self.runtime is None:
            return
        if self.mission is None:
            self.runtime_say("no mission picked: press m")
            return
        self.runtime.start_mission(self.mission, self.controller)

    def action_abort(self) -> None:
        if self.runtime is not None:
            self.runtime.abort()

    def action_axis(self) -> None:
        self.axis = (self.axis + 1) % len(PLOT_AXES)
        main = self._main()
        if self.last_view is not None and main is not None:
            self.draw_plots(self.last_view, main)

    def action_units(self) -> None:
        self.unit = (self.unit + 1) % len(UNITS)
        if self.last_view is not None:
            self.show(self.last_view)

    def action_pick_mission(self) -> None:
        items = [(str(i), e.path.stem if e.mission else f"{e.path.stem} (broken)",
                  mission_summary(e)) for i, e in enumerate(self.entries)]  # fmt: skip

        def chosen(key: str | None) -> None:
            if key is None:
                return
            entry = self.entries[int(key)]
            if entry.mission is None:
                self.runtime_say(f"cannot fly {entry.path}: {entry.error}")
                return
            self.mission = entry.mission
            self.guard = entry.mission.guard
            self.controller = entry.mission.controller
            self.runtime_say(f"mission {entry.mission.name} ({entry.path}); s starts it")

        self.push_screen(PickerScreen("Missions", items), chosen)

    def action_pick_controller(self) -> None:
        items = [(name, name, spec.summary) for name, spec in CONTROLLERS.items()]

        def chosen(key: str | None) -> None:
            if key is not None:
                self.controller = key
                self.runtime_say(f"controller {key}")

        self.push_screen(PickerScreen("Controllers", items), chosen)

    def action_params(self) -> None:
        if self.runtime is None or not self.runtime.connected:
            self.runtime_say("parameters: connect first (c)")
            return
        self.push_screen(ParamScreen(self.runtime))

    def action_sim(self) -> None:
        if self.runtime is None or self.runtime.sim_vehicle is None:
            self.runtime_say("the disturbance panel needs --sim")
            return
        self.push_screen(SimScreen(self, self.runtime))

    def action_quit_console(self) -> None:
        armed = self.last_view is not None and self.last_view.telemetry.armed
        if armed and not self.quit_gesture.press(time.monotonic()):
            self.runtime_say("the vehicle is armed: q again within 2 s aborts, lands and quits")
            return
        self.exit()

    def on_unmount(self) -> None:
        self.frozen = True  # no more redraws: the widgets are going
        if self.refresh_timer is not None:
            self.refresh_timer.stop()
        if self.runtime is not None:
            self.runtime.close()
