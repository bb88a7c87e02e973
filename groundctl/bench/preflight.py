"""``groundctl preflight``: a small campaign of lockstep flights of one mission, before
it is flown, on the vehicle its file describes — the identified attitude loop over the
point mass (:class:`sim_bridge.identified.IdentifiedVehicle`), through the flight core and
sim-bridge's PX4 as every lockstep flight is — with the identification's uncertainty and
the lab's drawn per flight:

- hover thrust ±10 % (a mass or a T_max that is off), the loop's ω_n ±15 % and its delay
  ±10 ms;
- mocap noise (0.1–1 mm per axis: a calibrated optical system's jitter) and dropout
  (0–10 % of frames);
- a constant wind up to the mission's strongest (none if it has none), from anywhere.

The mission's other disturbances (fans, payloads, motor faults) act on a rigid body the
vehicle file does not describe and are left out, said in the report. The probability of
losing control comes with its 95 % Wilson interval, as the campaigns' does
(:func:`groundctl.bench.campaign.report.wilson`), and the RMSE median and p95 over the
flights that kept control. Flights run on Ray when it is installed, else one by one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundctl.bench.campaign.report import wilson
from groundctl.control.registry import controller_spec, make_controller
from groundctl.flight.core import FlightPlan
from groundctl.logs.metrics import tracking_metrics
from groundctl.mission.schema import Disturbance, Mission
from groundctl.mission.vehicle_model import VehicleModel
from sim_bridge import lockstep
from sim_bridge.identified import VehicleDifference, file_vehicle
from sim_bridge.sim import MocapModel

FLIGHTS = 40
"""Flights per controller by default: a minute's work on two cores."""
RAY_FROM = 12
"""Flights below which a plain loop is done before Ray has started its workers."""
HOVER_THRUST_ERROR = 0.10
FREQUENCY_ERROR = 0.15
DELAY_ERROR = 0.010
MOCAP_NOISE = (0.0001, 0.001)
MOCAP_DROPOUT = 0.10
WIND_PARAMS = ("SIM_WIND_N", "SIM_WIND_E", "SIM_WIND_D")


@dataclass(frozen=True)
class Draw:
    """One flight's conditions."""

    index: int
    seed: int
    hover_thrust_error: float
    frequency_error: float
    delay_error: float
    mocap_noise: float
    mocap_dropout: float
    wind_speed: float
    wind_direction_deg: float


def draws(mission: Mission, count: int, seed: int) -> list[Draw]:
    """``count`` flights' conditions, each from its own seed (the same on any machine)."""
    strongest = mission_wind(mission)
    out = []
    for index in range(count):
        digest = hashlib.sha256(f"{seed}/{index}".encode()).digest()
        flight_seed = int.from_bytes(digest[:4], "little") & 0x7FFFFFFF
        rng = np.random.default_rng(flight_seed)
        u = rng.uniform(-1.0, 1.0, 3)
        out.append(Draw(
            index, flight_seed, HOVER_THRUST_ERROR * u[0], FREQUENCY_ERROR * u[1],
            DELAY_ERROR * u[2], float(rng.uniform(*MOCAP_NOISE)),
            float(rng.uniform(0.0, MOCAP_DROPOUT)), float(rng.uniform(0.0, strongest)),
            float(rng.uniform(0.0, 360.0)),
        ))  # fmt: skip
    return out


def mission_wind(mission: Mission) -> float:
    """m/s: the strongest constant wind of the mission's schedule (0: none)."""
    strongest = 0.0
    for change in mission.disturbances:
        values = dict(change.params)
        if any(name in values for name in WIND_PARAMS):
            wind = [values.get(name, 0.0) for name in WIND_PARAMS]
            strongest = max(strongest, math.hypot(*wind))
    return strongest


def left_out(mission: Mission) -> list[str]:
    """The mission's disturbances a vehicle file cannot fly (all but wind)."""
    return [change.summary for change in mission.disturbances
            if any(name not in WIND_PARAMS for name, _ in change.params)]  # fmt: skip


def fly_draw(mission: Mission, vehicle: VehicleModel, name: str, draw: Draw) -> dict[str, Any]:
    """One lockstep flight of ``mission`` with controller ``name`` under ``draw``."""
    assert vehicle.attitude_loop is not None
    started = time.process_time()
    spec = controller_spec(name)
    rate = mission.rate_hz or spec.rate_hz
    model = vehicle.known_model()
    heading = math.radians(draw.wind_direction_deg)
    wind = (draw.wind_speed * math.cos(heading), draw.wind_speed * math.sin(heading), 0.0)
    said = f"wind {draw.wind_speed:.1f} m/s"
    schedule = [Disturbance(0.0, tuple(zip(WIND_PARAMS, wind, strict=True)), said)]
    plan = FlightPlan.for_mission(mission, rate, model.hover_thrust, disturbances=schedule)
    difference = VehicleDifference(draw.hover_thrust_error, draw.frequency_error,
                                   draw.delay_error)  # fmt: skip
    sim = file_vehicle(vehicle, rate, difference, draw.seed)
    controller = make_controller(name, model, 1.0 / rate, mission.config_for(name))
    mocap = MocapModel(position_noise=draw.mocap_noise, dropout=draw.mocap_dropout,
                       seed=draw.seed)  # fmt: skip
    flight = lockstep.fly(sim, controller, plan, mocap)  # type: ignore[arg-type]
    outcome = flight.outcome
    refused = outcome.kind == "refused"  # the reference or a gate: no flight to judge
    lost = not refused and (outcome.kind != "completed" or bool(outcome.then))
    metrics = tracking_metrics(flight.log.t_outer, flight.truth, flight.log.reference,
                               plan.tracking_window)  # fmt: skip
    return dataclasses.asdict(draw) | {
        "controller": name,
        "lost": lost,
        "refused": refused,
        "reason": outcome.summary,
        "rmse_m": math.nan if lost or refused else float(metrics["rmse_m"]),  # type: ignore[arg-type]
        "cpu_s": time.process_time() - started,
    }


@dataclass(frozen=True)
class Prediction:
    """One controller's preflight."""

    controller: str
    flights: int
    """Flown (not refused)."""
    lost: int
    interval: tuple[float, float]
    rmse_p50: float
    rmse_p95: float
    rows: list[dict[str, Any]] = field(repr=False)
    refused: str = ""
    """Why flights were refused before they flew (the reference left the fence), if any."""

    @property
    def loss_probability(self) -> float:
        return self.lost / self.flights if self.flights else math.nan

    def describe(self) -> str:
        if not self.flights:
            return f"{self.controller}: every flight refused before it flew: {self.refused}"
        low, high = self.interval
        said = (
            f"{self.controller}: P(lost control) {self.loss_probability:.3f} "
            f"[{low:.3f}, {high:.3f}] ({self.lost} of {self.flights}); RMSE p50 "
            f"{self.rmse_p50:.4f} m, p95 {self.rmse_p95:.4f} m"
        )
        return said + (f"; some refused: {self.refused}" if self.refused else "")


def summarise(name: str, rows: list[dict[str, Any]]) -> Prediction:
    """Refused flights apart (as the campaigns count them); RMSE over those kept."""
    flown = [r for r in rows if not r["refused"]]
    lost = sum(bool(r["lost"]) for r in flown)
    rmse = np.array([r["rmse_m"] for r in flown if not r["lost"]], dtype=float)
    p50 = float(np.median(rmse)) if len(rmse) else math.nan
    p95 = float(np.percentile(rmse, 95)) if len(rmse) else math.nan
    refused = sorted({r["reason"] for r in rows if r["refused"]})
    return Prediction(name, len(flown), lost, wilson(lost, len(flown)), p50, p95, rows,
                      "; ".join(refused))  # fmt: skip


def preflight(
    mission: Mission,
    vehicle: VehicleModel,
    controllers: list[str],
    flights: int = FLIGHTS,
    seed: int = 2026,
    workers: int | None = None,
    use_ray: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> list[Prediction]:
    """Fly ``flights`` draws per controller; Ray when installed and ``use_ray``
    (``workers`` CPUs, default every core) for :data:`RAY_FROM` flights or more, else a
    plain loop."""
    if vehicle.attitude_loop is None:
        raise ValueError(f"{vehicle.source}: preflight needs the vehicle file's attitude loop "
                         "(groundctl identify writes it)")  # fmt: skip
    if flights < 1:
        raise ValueError(f"preflight needs at least one flight, got {flights}")
    jobs = [(name, draw) for name in controllers for draw in draws(mission, flights, seed)]
    results = _run(mission, vehicle, jobs, workers, use_ray, progress)
    return [summarise(name, [r for r in results if r["controller"] == name])
            for name in controllers]  # fmt: skip


def _run(
    mission: Mission,
    vehicle: VehicleModel,
    jobs: list[tuple[str, Draw]],
    workers: int | None,
    use_ray: bool,
    progress: Callable[[int, int], None] | None,
) -> list[dict[str, Any]]:
    parallel = (workers or os.cpu_count() or 1) > 1 and len(jobs) >= RAY_FROM
    ray = _ray() if use_ray and parallel else None
    if ray is None:
        out = []
        for done, (name, draw) in enumerate(jobs, start=1):
            out.append(fly_draw(mission, vehicle, name, draw))
            if progress:
                progress(done, len(jobs))
        return out
    from groundctl.bench.campaign.runner import ray_session

    with ray_session(None, workers) as session:
        task = session.remote(num_cpus=1, max_retries=1)(fly_draw)
        shared_mission, shared_vehicle = session.put(mission), session.put(vehicle)
        pending = [task.remote(shared_mission, shared_vehicle, name, draw) for name, draw in jobs]
        results = []
        while pending:
            ready, pending = session.wait(pending, num_returns=1)
            results += session.get(ready)
            if progress:
                progress(len(results), len(jobs))
    return sorted(results, key=lambda r: (r["controller"], r["index"]))


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        return None
    return ray
