"""PX4's own log of the flight (ULog), downloaded into the flight's folder through
MAVSDK's log files plugin once the vehicle has disarmed (PX4 closes it then), and aligned
to ticks.csv (:mod:`groundctl.logs.px4_log`): the same flight opens in PX4 Flight Review
and groundctl's plots put PX4's attitude estimate and setpoint beside groundctl's.

Whatever goes wrong (no log, a vehicle that keeps none, a slow link) is a line in the
flight's events, never a failed flight.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundctl.logs.px4_log import BootClock, align

LIST_TIMEOUT = 10.0
"""s for the vehicle to list its logs."""
BYTES_PER_SECOND = 50_000.0
"""The slowest download allowed (LOG_DATA over a loaded link), for its timeout."""
CLOSE_WAIT = 1.5
"""s after disarming for PX4's logger to close the file."""


async def download_flight_log(
    system: Any, folder: Path, clock: BootClock, began: float, say: Callable[[str], None]
) -> Path | None:
    """The vehicle's newest log as ``folder/px4.ulg`` and ``folder/px4.csv``; None (and
    said why) if there is none."""
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync

    await asyncio.sleep(CLOSE_WAIT)
    plugin = LogFilesAsync(system)
    try:
        entries = await asyncio.wait_for(plugin.get_entries(), LIST_TIMEOUT)
    except Exception as err:  # LogFilesError, a timeout: the vehicle keeps no logs here
        none = getattr(getattr(err, "_result", None), "name", "") == "NO_LOGFILES"
        said = "none kept (SDLOG_MODE -1, or sim-bridge)" if none else f"not listed ({_why(err)})"
        say(f"PX4 log: {said}; the flight is complete without it")
        return None
    if not entries:
        say("PX4 log: none kept (SDLOG_MODE -1?); the flight is complete without it")
        return None
    newest = max(entries, key=lambda e: (e.date, e.id))  # PX4 numbers them as listed
    target = folder / "px4.ulg"
    timeout = 30.0 + newest.size_bytes / BYTES_PER_SECOND
    try:
        await asyncio.wait_for(_download(plugin, newest, target), timeout)
    except Exception as err:
        say(f"PX4 log {newest.id} ({newest.size_bytes / 1e6:.1f} MB): download failed "
            f"({_why(err)}); the flight is complete without it")  # fmt: skip
        target.unlink(missing_ok=True)
        return None
    record = clock.record() | {"log_id": newest.id, "log_date": newest.date,
                                "size_bytes": newest.size_bytes}  # fmt: skip
    (folder / "px4_clock.json").write_text(json.dumps(record, indent=2), encoding="utf-8")
    clock.save(folder / "px4_clock.csv")
    try:
        rows = align(target, clock, began, folder / "px4.csv")
    except Exception as err:  # a log pyulog cannot read is still Flight Review's to open
        say(f"PX4 log {target.name}: not aligned ({_why(err)})")
        return target
    say(f"PX4 log {newest.id} ({newest.size_bytes / 1e6:.1f} MB, {newest.date}) in "
        f"{target.name}; {rows} attitude samples aligned in px4.csv (clock from "
        f"{record['samples']} messages)")  # fmt: skip
    return target


async def _download(plugin: Any, entry: Any, target: Path) -> None:
    async for _result, _progress in plugin.download_log_file(entry, str(target)):
        pass


def _why(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
