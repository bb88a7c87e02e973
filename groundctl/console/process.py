"""The console's flight runtime in a process of its own: the screen and the control loop
then share no interpreter lock, so drawing cannot delay a tick (measured in the README).
:class:`RuntimeProcess` offers the screen what :class:`ConsoleRuntime` does, over a
pipe: commands go down, the runtime's view comes back five times a second, and a
parameter read or write comes back as a future.

If the screen goes away (closed pipe), the flight process aborts any flight in progress
(hold, then land) before it exits; Ctrl-C in the terminal does not reach it."""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import itertools
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from groundctl.console.runtime import ConsoleRuntime, FlightState, RuntimeView, mavsdk_log_to
from groundctl.link.vehicle import TelemetrySnapshot
from groundctl.mission.schema import Disturbance, Mission
from groundctl.mission.vehicle_model import VehicleModel

ASYNC_CALLS = {"params", "set_param"}
"""Runtime methods whose answer comes later (a concurrent future in the runtime)."""


def _serve(conn: multiprocessing.connection.Connection, options: dict[str, Any],
           period: float, stderr_path: str) -> None:  # fmt: skip
    """The flight process: one ConsoleRuntime, driven by the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the screen decides when to stop
    with open(stderr_path, "a", encoding="utf-8") as errors:
        sys.stdout = sys.stderr = errors  # anything printed must not reach the terminal
        runtime = ConsoleRuntime(**options)
        send_lock = threading.Lock()

        def send(message: tuple[Any, ...]) -> None:
            with send_lock:
                conn.send(message)

        with mavsdk_log_to(runtime.say):
            runtime.start()
            stop = threading.Event()

            def publish() -> None:
                while not stop.wait(period):
                    try:
                        send(("view", runtime.view()))
                    except (OSError, EOFError):
                        return

            publisher = threading.Thread(target=publish, name="views", daemon=True)
            publisher.start()
            try:
                while True:
                    try:
                        request = conn.recv()
                    except (EOFError, OSError):  # the screen is gone
                        break
                    kind, ident, name, args = request
                    if kind == "close":
                        break
                    try:
                        result = getattr(runtime, name)(*args)
                    except Exception as err:
                        send(("error", ident, _plain(err)))
                        continue
                    if name in ASYNC_CALLS:
                        result.add_done_callback(
                            lambda done, ident=ident: send(_answer(ident, done))
                        )
                    else:  # the others answer at once (a bool at most)
                        send(("result", ident, result if isinstance(result, bool) else None))
            finally:
                stop.set()
                runtime.close()
                with send_lock:
                    conn.close()


def _plain(err: BaseException) -> Exception:
    """An exception that survives pickling (MAVSDK's may not), with the same words."""
    return err if isinstance(err, ConnectionError | ValueError) else RuntimeError(str(err))


def _answer(ident: int, done: concurrent.futures.Future[Any]) -> tuple[str, int, Any]:
    err = done.exception()
    return ("error", ident, _plain(err)) if err is not None else ("result", ident, done.result())


class RuntimeProcess:
    """A :class:`ConsoleRuntime` in a child process, with the same methods."""

    def __init__(
        self,
        connect_url: str,
        mocap_url: str | None,
        log_root: Path,
        position_source: str = "mocap",
        sim_vehicle: str | None = None,
        timeout: float = 60.0,
        period: float = 0.2,
        inner: str = "cfo",
        vehicle_model: VehicleModel | None = None,
    ) -> None:
        self.sim_vehicle = sim_vehicle
        self.options: dict[str, Any] = dict(
            connect_url=connect_url, mocap_url=mocap_url, log_root=log_root,
            position_source=position_source, sim_vehicle=sim_vehicle, timeout=timeout,
            inner=inner, vehicle_model=vehicle_model, owner_pid=os.getpid(),
        )  # fmt: skip
        self.period = period
        self.origin = time.monotonic()
        self.latest = RuntimeView(
            connected=False, connecting=False, sim=sim_vehicle is not None,
            telemetry=TelemetrySnapshot(), heartbeat_age=float("inf"), mocap=None,
            tracked=False, forwarded=0, forward_rate=0.0, loop_rate=0.0,
            loop_jitter=float("nan"), loop_overruns=0, flight=None, origin=self.origin,
        )  # fmt: skip
        self._ids = itertools.count()
        self._waiting: dict[int, concurrent.futures.Future[Any]] = {}
        self._lock = threading.Lock()
        self.process: Any = None
        self.conn: multiprocessing.connection.Connection | None = None

    # -- plumbing ----------------------------------------------------------------------
    def start(self) -> None:
        context = multiprocessing.get_context("spawn")  # no MAVSDK threads forked
        parent, child = context.Pipe()
        log_root = Path(self.options["log_root"])
        log_root.mkdir(parents=True, exist_ok=True)
        self.process = context.Process(
            target=_serve, name="groundctl-flight", daemon=False,
            args=(child, self.options, self.period, str(log_root / "console-runtime.log")),
        )  # fmt: skip
        self.process.start()
        child.close()
        self.conn = parent
        threading.Thread(target=self._receive, name="runtime-views", daemon=True).start()

    def _receive(self) -> None:
        assert self.conn is not None
        while True:
            try:
                message = self.conn.recv()
            except (EOFError, OSError):
                ended = (*self.latest.events, (time.monotonic(), "the flight process has ended"))
                self.latest = dataclasses.replace(
                    self.latest, connected=False, events=ended,
                    event_count=self.latest.event_count + 1,
                )  # fmt: skip
                for waiting in list(self._waiting.values()):
                    waiting.set_exception(ConnectionError("the flight process has ended"))
                return
            if message[0] == "view":
                self.latest = message[1]
                continue
            kind, ident, value = message
            if ident not in self._waiting:
                continue
            future = self._waiting.pop(ident)
            if kind == "error":
                future.set_exception(value)
            else:
                future.set_result(value)

    def call(self, name: str, *args: Any) -> concurrent.futures.Future[Any]:
        """Ask the runtime to run ``name(*args)``; its answer arrives in the future."""
        future: concurrent.futures.Future[Any] = concurrent.futures.Future()
        ident = next(self._ids)
        with self._lock:
            self._waiting[ident] = future
            if self.conn is None:
                future.set_exception(ConnectionError("the flight process is not running"))
                return future
            try:
                self.conn.send(("call", ident, name, args))
            except (OSError, ValueError) as err:
                self._waiting.pop(ident, None)
                future.set_exception(ConnectionError(f"the flight process is gone: {err}"))
        return future

    def close(self, timeout: float = 25.0) -> None:
        """Abort a flight in progress, disconnect, stop sim-bridge, end the process."""
        if self.conn is not None:
            with self._lock, contextlib.suppress(OSError, ValueError):
                self.conn.send(("close", -1, "", ()))
        if self.process is not None:
            self.process.join(timeout)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(5)

    # -- the runtime's methods ---------------------------------------------------------
    def say(self, text: str) -> None:
        """Into the message log (said by the screen itself)."""
        self.call("say", text)

    def view(self) -> RuntimeView:
        return self.latest

    @property
    def connected(self) -> bool:
        return self.latest.connected

    @property
    def flight(self) -> FlightState | None:
        return self.latest.flight

    def connect(self) -> None:
        self.call("connect")

    def command(self, name: str) -> None:
        self.call("command", name)

    def kill(self) -> None:
        self.call("kill")

    def abort(self) -> None:
        self.call("abort")

    def start_mission(self, mission: Mission, controller: str) -> bool:
        self.call("start_mission", mission, controller)
        return True

    def apply(self, change: Disturbance) -> None:
        self.call("apply", change)

    def gust(self, change: Disturbance, after: Disturbance, seconds: float) -> None:
        self.call("gust", change, after, seconds)

    def set_param(self, name: str, value: float, integer: bool) -> concurrent.futures.Future[Any]:
        return self.call("set_param", name, value, integer)

    def params(self) -> concurrent.futures.Future[Any]:
        return self.call("params")

    def stop_sim(self) -> None:
        """Stop sim-bridge (tests: the vehicle goes silent)."""
        self.call("stop_sim").result(15)
