"""Fly sim-bridge from MAVSDK, as you would PX4 SITL: discover, arm, take off, a few
seconds of offboard attitude control, hold, land.

    sim-bridge &                      # API link to udp 14540
    .venv/bin/python examples/mavsdk_session.py [udpin://0.0.0.0:14540]
"""

from __future__ import annotations

import asyncio
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync


async def first(stream, where=lambda item: True):
    async for item in stream:
        if where(item):
            return item
    raise RuntimeError("stream ended")


async def main(url: str) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30)
        if system is None:
            sys.exit(f"no autopilot on {url}: is sim-bridge running?")
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        offboard, param = OffboardAsync(system), ParamAsync(system)
        print(
            "autopilot:",
            (await system.autopilot_type()).name,
            "vehicle:",
            (await system.vehicle_type()).name,
        )
        health = await first(telemetry.subscribe_health(), lambda h: h.is_armable)
        print("health:", health)
        print(
            "inner loop:",
            await param.get_param_int("SIM_INNER_LOOP"),
            "MCPCC_R_K1:",
            await param.get_param_float("MCPCC_R_K1"),
        )
        await action.set_takeoff_altitude(1.5)
        await action.arm()
        print("armed; taking off to 1.5 m")
        await action.takeoff()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)
        position = await first(telemetry.subscribe_position())
        print(f"holding at {position.relative_altitude_m:.2f} m")
        await offboard.set_attitude(Attitude(0.0, -5.0, 0.0, 0.55))
        await offboard.start()
        print("flight mode:", (await first(telemetry.subscribe_flight_mode())).name)
        await asyncio.sleep(2.0)
        pv = await first(telemetry.subscribe_position_velocity_ned())
        print(
            f"after 2 s pitched 5° nose down: north {pv.position.north_m:+.2f} m, "
            f"v_north {pv.velocity.north_m_s:+.2f} m/s"
        )
        await offboard.stop()
        print(
            "offboard stopped, flight mode:", (await first(telemetry.subscribe_flight_mode())).name
        )
        await action.land()
        await first(telemetry.subscribe_armed(), lambda armed: not armed)
        print("landed and disarmed")


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1] if len(sys.argv) > 1 else "udpin://0.0.0.0:14540"))
