"""Scripted flights, as labs script Crazyswarm or MAVSDK: each call returns when its part
of the flight is done, and the whole script is one flight through the same flight core,
gates and guard as ``groundctl fly``, logged in one folder.

::

    from groundctl.api import connect

    with connect(sim=True) as drone:           # or connect("udpin://127.0.0.1:14540",
        drone.takeoff(1.0)                     #            mocap="natnet://127.0.0.1")
        drone.circle(radius=1.0, speed=0.5)
        drone.trajectory("missions/trajectories/lemniscate.csv")
        drone.hover(2.0)
        result = drone.land()
    print(result.metrics["rmse_m"], result.folder)

:meth:`Drone.takeoff` runs the gates, arms and takes off; every later call appends a
segment (the mission file's types, :data:`groundctl.mission.schema.SEGMENT_FIELDS`) to
the reference, which holds the last point between calls. A segment that would leave the
guard's geofence is refused (:class:`~groundctl.mission.schema.MissionError`) before it is
flown; a flight the guard stopped, or another source took, raises :class:`FlightEndedError`
from the call that was waiting. Leaving the ``with`` block mid-flight lands (an exception
there: hold, then land).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from groundctl.control.types import Reference, Vec
from groundctl.flight.core import Outcome, Phase, TickRow
from groundctl.mission.schema import (
    FieldReader,
    GuardLimits,
    MissionError,
    build_segment,
    check_segment,
    load_mission,
    parse_mission,
    plain,
)
from groundctl.mission.trajectory import Hold, Segment
from groundctl.mission.trajectory_file import SampledTrajectory, load_trajectory
from groundctl.mission.vehicle_model import load_vehicle_model
from groundctl.runtime.flight import FlightControls, FlightOptions, FlightResult

LEAD = 0.05
"""s after a call that its segment starts, when the reference was holding."""


class FlightEndedError(RuntimeError):
    """The flight ended before the call's segment was flown (the guard, another source)."""

    def __init__(self, result: FlightResult | None, outcome: Outcome | None) -> None:
        self.result = result
        said = outcome.summary if outcome is not None else "the flight did not start"
        folder = f" (log {result.folder})" if result is not None else ""
        super().__init__(f"the flight ended: {said}{folder}")


class ScriptedReference:
    """A reference that grows as the script calls: segments back to back, the last point
    held after them; ``duration`` is infinite until :meth:`close`."""

    def __init__(self, takeoff: dict[str, Any], guard: GuardLimits) -> None:
        self.guard = guard
        self.takeoff = takeoff
        self.segments: list[Segment] = []
        self.starts: list[float] = []
        self.scored_from = 0.0
        self.landing_at = math.inf
        self.closed = False
        self.lock = threading.Lock()

    # -- what the flight core reads ------------------------------------------------------
    def trajectory_from(self, start: tuple[float, float, float]) -> ScriptedReference:
        """The takeoff from where the vehicle stands (the core's first pose)."""
        point = np.array(start, dtype=np.float64)
        takeoff = build_segment(self.takeoff, point)
        self._check(takeoff, point)
        self._add(takeoff, 0.0)
        self.scored_from = self.end
        return self

    @property
    def duration(self) -> float:
        return self.end if self.closed else math.inf

    @property
    def end(self) -> float:
        return self.starts[-1] + self.segments[-1].duration if self.segments else 0.0

    def tracking_window(self) -> tuple[float, float]:
        return self.scored_from, self.landing_at

    def at(self, t: float) -> Reference:
        with self.lock:
            index = max(0, np.searchsorted(self.starts, t, side="right") - 1)
            segment, start = self.segments[index], self.starts[index]
            if t <= start + segment.duration:
                return segment.at(t - start)
            last = segment.at(segment.duration)
        return Reference(last.position, yaw=last.yaw)

    # -- what the script does ------------------------------------------------------------
    def append(self, seg: dict[str, Any], now: float, landing: bool = False) -> float:
        """Add a checked segment starting at mission time ``now`` (or where the last one
        ends, if later); refused if it leaves the geofence. Returns when it ends."""
        with self.lock:
            begin = max(self.end, now + LEAD)
            last = self.segments[-1]
            point = last.at(last.duration).position.copy()
        segment = build_segment(seg, point)
        self._check(segment, point)
        with self.lock:
            if begin > self.end + 1e-9:  # the reference held the last point meanwhile
                self.segments.append(Hold(point, begin - self.end, last.at(last.duration).yaw))
                self.starts.append(begin - self.segments[-1].duration)
            self._add(segment, begin)
            if landing:
                self.landing_at, self.closed = begin, True
            return self.end

    def _add(self, segment: Segment, begin: float) -> None:
        self.starts.append(begin)
        self.segments.append(segment)

    def _check(self, segment: Segment, point: Vec) -> None:
        lo, hi = np.array(self.guard.geofence_min), np.array(self.guard.geofence_max)
        for t in np.arange(0.0, segment.duration + 0.05, 0.05):
            p = segment.at(min(float(t), segment.duration)).position
            if np.any(p < lo) or np.any(p > hi) or -float(p[2]) > self.guard.max_altitude:
                raise MissionError(
                    f"the segment leaves the guard's limits {t:.1f} s in, at {plain(p)} "
                    f"from {plain(point)} (geofence {plain(lo)}..{plain(hi)}, max altitude "
                    f"{self.guard.max_altitude:g} m); not flown"
                )


class Drone:
    """One vehicle and the flight a script makes of it; see the module docstring."""

    def __init__(
        self,
        connect_url: str | None = None,
        mocap: str | None = "natnet://127.0.0.1",
        sim: bool = False,
        mission: str | Path | None = None,
        model: str | Path | None = None,
        controller: str | None = None,
        vehicle: str | None = None,
        log_dir: str | Path = "logs",
        verbose: bool = False,
    ) -> None:
        """``sim``: start sim-bridge in loopback (airframe ``vehicle``, default the
        mission's); else ``connect_url`` (MAVSDK) and ``mocap``. ``mission``: the file
        whose controller, gains, vehicle and guard the script flies with (default: the
        published gains, the guard's defaults); ``model``: a vehicle file."""
        from groundctl.runtime.session import FlightSetup, known_vehicle

        base = (
            load_mission(mission)
            if mission is not None
            else parse_mission("[[segment]]\ntype = 'hover'\nduration = 1.0\n", "<script>")
        )
        self.mission = dataclasses.replace(base, name=f"script-{base.name}")
        self.controller = controller or self.mission.controller
        self.sim, self.vehicle = sim, vehicle or self.mission.vehicle
        self.connect_url = connect_url or "udpin://127.0.0.1:14540"
        self.mocap = mocap
        self.log_dir = Path(log_dir)
        self.verbose = verbose
        vehicle_file = load_vehicle_model(model) if model is not None else None
        setup = FlightSetup(sim=sim, sim_vehicle=vehicle, vehicle_model=vehicle_file)
        self.known, self.vehicle_file = known_vehicle(self.mission, setup)
        self.reference: ScriptedReference | None = None
        self.controls: FlightControls | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.thread: threading.Thread | None = None
        self.result: FlightResult | None = None
        self.error: BaseException | None = None
        self.t = 0.0
        self.phase = Phase.PREFLIGHT
        self.outcome: Outcome | None = None
        self.stack = contextlib.ExitStack()

    # -- the calls -----------------------------------------------------------------------
    def takeoff(self, altitude: float, speed: float = 0.5) -> None:
        """Run the gates, arm, take off to ``altitude`` m; returns at that altitude."""
        if self.thread is not None:
            raise RuntimeError("takeoff starts the flight: it is already flying")
        seg = self._segment({"type": "takeoff", "altitude": altitude, "speed": speed})
        self.reference = ScriptedReference(seg, self.mission.guard)
        self._start()
        while self.phase != Phase.MISSION or not self.reference.segments:
            self._alive()
            time.sleep(0.02)
        self._wait(self.reference.end)

    def hover(self, duration: float) -> None:
        self.fly("hover", duration=duration)

    def goto(self, north: float, east: float, down: float, speed: float = 0.5) -> None:
        self.fly("goto", position=[north, east, down], speed=speed)

    def circle(self, radius: float, speed: float = 0.5, laps: float = 1.0) -> None:
        self.fly("circle", radius=radius, speed=speed, laps=laps)

    def figure8(self, size: float, speed: float = 0.5, laps: float = 1.0) -> None:
        self.fly("figure8", size=size, speed=speed, laps=laps)

    def trajectory(
        self,
        source: str | Path | tuple[Vec, Vec] | Vec,
        frame: str | None = None,
        time_scale: float = 1.0,
        speed: float = 0.5,
    ) -> None:
        """Fly a trajectory: a file (either format), or samples — ``(t, positions)`` or
        one array with columns ``t, north, east, down`` — reached at ``speed`` m/s."""
        if isinstance(source, str | Path):
            curve: Any = load_trajectory(source, frame, time_scale)
        else:
            t, positions = source if isinstance(source, tuple) else (source[:, 0], source[:, 1:4])
            curve = SampledTrajectory(np.asarray(t), np.asarray(positions), time_scale=time_scale,
                                      source="<samples>")  # fmt: skip
        self._append({"type": "trajectory", "curve": curve, "speed": speed})

    def fly(self, kind: str, **fields: Any) -> None:
        """Any segment type of a mission file, with its fields: ``fly("helix", radius=1)``."""
        if kind in ("takeoff", "land", "trajectory"):
            raise ValueError(f"use drone.{kind}() for a {kind}")
        self._append(self._segment({"type": kind, **fields}))

    def land(self, speed: float = 0.4) -> FlightResult:
        """Descend to the ground, land and disarm; the flight's result."""
        if self.reference is None:
            raise RuntimeError("not flying: takeoff first")
        seg = self._segment({"type": "land", "speed": speed})
        if self.thread is not None and self.thread.is_alive():
            self.reference.append(seg, self.t, landing=True)
        return self._finish()

    # -- context -------------------------------------------------------------------------
    def __enter__(self) -> Drone:
        return self

    def __exit__(self, kind: Any, error: Any, trace: Any) -> None:
        if self.thread is not None and self.thread.is_alive():
            if kind is None and self.reference is not None and not self.reference.closed:
                self.land()
            else:
                self._abort()
                self._finish(raise_ended=False)
        self.stack.close()

    # -- inside --------------------------------------------------------------------------
    def _segment(self, seg: dict[str, Any]) -> dict[str, Any]:
        return check_segment(FieldReader("", "<script>"), seg, 0, self.mission.guard)

    def _append(self, seg: dict[str, Any]) -> None:
        if self.reference is None or self.thread is None:
            raise RuntimeError("not flying: takeoff first")
        self._alive()
        self._wait(self.reference.append(seg, self.t))

    def _start(self) -> None:
        from groundctl.runtime.session import run_flight, sim_bridge

        link_url, pose_url, receipts = self.connect_url, self.mocap, None
        if self.sim:
            link = self.stack.enter_context(sim_bridge(self.vehicle, True))
            link_url, pose_url, receipts = link.mavlink, link.mocap, link.receipts_port
        loop_model = self.vehicle_file.attitude_loop if self.vehicle_file else None
        options = FlightOptions(
            self.controller, apply_disturbances=self.sim, attitude_loop=loop_model,
            receipts_port=receipts, on_phase=self._on_phase, script=self.reference,
            mission_file=self.mission.source,
        )  # fmt: skip
        out = sys.stderr if self.verbose else None

        def run() -> None:
            async def flight() -> FlightResult:
                self.loop = asyncio.get_running_loop()
                self.controls = FlightControls()
                return await run_flight(self.mission, self.known, link_url, pose_url,
                                        self.log_dir, options, progress=self._on_tick,
                                        controls=self.controls, events=out)  # fmt: skip

            try:
                self.result = asyncio.run(flight())
            except BaseException as err:  # told to the script's thread
                self.error = err

        self.thread = threading.Thread(target=run, name="groundctl-flight", daemon=True)
        self.thread.start()

    def _on_tick(self, row: TickRow, total: float) -> None:
        self.t = row.t

    def _on_phase(self, phase: Phase, outcome: Outcome) -> None:
        self.phase, self.outcome = phase, outcome

    def _alive(self) -> None:
        assert self.thread is not None
        if self.phase not in (Phase.PREFLIGHT, Phase.ARMING, Phase.OFFBOARD, Phase.MISSION) or (
            not self.thread.is_alive()
        ):
            self._finish(raise_ended=False)
            if self.error is not None:
                raise self.error
            raise FlightEndedError(self.result, self.outcome)

    def _wait(self, until: float) -> None:
        while self.t < until:
            self._alive()
            time.sleep(0.02)

    def _abort(self) -> None:
        if self.loop is not None and self.controls is not None:
            self.loop.call_soon_threadsafe(self.controls.abort.set)

    def _finish(self, raise_ended: bool = True) -> FlightResult:
        if self.thread is not None:
            self.thread.join()
        if self.error is not None and raise_ended:
            raise self.error
        if self.result is None:
            raise FlightEndedError(None, self.outcome)
        if raise_ended and not self.result.completed:
            raise FlightEndedError(self.result, self.result.outcome)
        return self.result


@contextlib.contextmanager
def connect(
    connect_url: str | None = None, mocap: str | None = "natnet://127.0.0.1", **options: Any
) -> Iterator[Drone]:
    """A :class:`Drone` for a ``with`` block (``sim=True``: sim-bridge in loopback)."""
    with Drone(connect_url, mocap, **options) as drone:
        yield drone
