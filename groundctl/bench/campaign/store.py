"""A campaign's results: one DuckDB database (``flights.duckdb`` in the campaign's
output folder), one row per flight, inserted and committed as each flight finishes (a
crash loses only the flights in progress), keyed by ``flight_id`` so a flight is never
stored twice. Also the ``runs`` of the command (when, how many, how fast) and the
campaign file's text."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path
from typing import Any

from groundctl.bench.campaign.flight import RESULTS
from groundctl.bench.campaign.spec import FACTORS

DATABASE = "flights.duckdb"
TEXT_RESULTS = ("status", "reason", "observer_input", "gains_flown", "phases", "events")
COLUMNS: dict[str, str] = {
    **{name: "DOUBLE" if f.kind == "number" else "VARCHAR" for name, f in FACTORS.items()},
    "seed": "BIGINT",
    "duration": "DOUBLE",
    "arm": "INTEGER",
    "flight_id": "VARCHAR PRIMARY KEY",
    **{
        name: "VARCHAR"
        if name in TEXT_RESULTS
        else "BOOLEAN"
        if name == "lost_control"
        else "DOUBLE"
        for name in RESULTS
    },
    "overrides": "VARCHAR",
    "worker": "VARCHAR",
    "finished_at": "DOUBLE",
}
"""Every column of ``flights``: the row's factors, seed and identity, then the results."""


class StoreError(RuntimeError):
    """The store cannot be opened (another run holds it) or is not a campaign's."""


def _duckdb() -> Any:
    try:
        import duckdb
    except ImportError:
        raise StoreError(
            'campaigns need Ray and DuckDB: pip install -e ".[campaign]" (make installs it)'
        ) from None
    return duckdb


class ResultStore:
    """The campaign database in ``folder``; ``read_only`` for reports."""

    def __init__(self, folder: str | Path, read_only: bool = False) -> None:
        duckdb = _duckdb()
        self.folder = Path(folder)
        self.run_started: float | None = None
        path = self.folder / DATABASE
        if read_only and not path.exists():
            raise StoreError(f"{self.folder}: no campaign results here (no {DATABASE})")
        self.folder.mkdir(parents=True, exist_ok=True)
        try:
            self.db = duckdb.connect(str(path), read_only=read_only)
        except duckdb.Error as err:
            raise StoreError(f"{path}: cannot open: {err}") from None
        if not read_only:
            columns = ", ".join(f'"{k}" {v}' for k, v in COLUMNS.items())
            self.db.execute(f"CREATE TABLE IF NOT EXISTS flights ({columns})")
            for name, kind in COLUMNS.items():  # a store made by an older groundctl
                if "PRIMARY" not in kind:
                    self.db.execute(f'ALTER TABLE flights ADD COLUMN IF NOT EXISTS "{name}" {kind}')
            self.db.execute(
                "CREATE TABLE IF NOT EXISTS runs (started_at DOUBLE, finished_at DOUBLE, "
                "flights INTEGER, workers INTEGER, address VARCHAR, host VARCHAR, "
                "stopped BOOLEAN)"
            )
            self.db.execute("CREATE TABLE IF NOT EXISTS campaign (source VARCHAR, text VARCHAR)")
            self.db.execute(
                "CREATE TABLE IF NOT EXISTS scaling (measured_at DOUBLE, host VARCHAR, "
                "flights INTEGER, serial_per_s DOUBLE, ray1_per_s DOUBLE, ray2_per_s DOUBLE, "
                "startup1_s DOUBLE, startup2_s DOUBLE)"
            )

    def close(self) -> None:
        self.db.close()

    def done(self) -> set[str]:
        """``flight_id`` of every stored flight."""
        return {r[0] for r in self.db.execute("SELECT flight_id FROM flights").fetchall()}

    def add(self, results: list[dict[str, Any]]) -> None:
        """Insert and commit finished flights, and count them to the run in progress
        (one transaction)."""
        if not results:
            return
        names = list(COLUMNS)
        marks = ", ".join("?" for _ in names)
        quoted = ", ".join(f'"{n}"' for n in names)
        now = time.time()
        values = []
        for result in results:
            row = {"finished_at": now, "overrides": "", "worker": ""} | result
            values.append([_plain(row.get(n)) for n in names])
        self.db.execute("BEGIN TRANSACTION")
        try:
            self.db.executemany(f"INSERT INTO flights ({quoted}) VALUES ({marks})", values)
            if self.run_started is not None:
                self.db.execute(
                    "UPDATE runs SET flights = flights + ?, finished_at = ? WHERE started_at = ?",
                    [len(values), now, self.run_started],
                )
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    def keep_text(self, source: str, text: str) -> bool:
        """Store the campaign file's text; False if the stored one differs (the file
        changed since the last run: its unchanged flights still count as done)."""
        stored = self.db.execute("SELECT text FROM campaign").fetchall()
        if not stored:
            self.db.execute("INSERT INTO campaign VALUES (?, ?)", [source, text])
            return True
        if stored[0][0] != text:
            self.db.execute("UPDATE campaign SET source = ?, text = ?", [source, text])
            return False
        return True

    def start_run(self, workers: int, address: str) -> None:
        """Record a run as it starts: its flights are counted as they are stored, and it
        reads as ``stopped`` (ended before flying all it had to) unless :meth:`end_run`
        says otherwise, so a killed run is on record too."""
        self.run_started = time.time()
        self.db.execute(
            "INSERT INTO runs VALUES (?, ?, 0, ?, ?, ?, TRUE)",
            [self.run_started, self.run_started, workers, address, socket.gethostname()],
        )

    def end_run(self, stopped: bool) -> None:
        self.db.execute(
            "UPDATE runs SET finished_at = ?, stopped = ? WHERE started_at = ?",
            [time.time(), stopped, self.run_started],
        )
        self.run_started = None

    def rows(self, where: str = "") -> list[dict[str, Any]]:
        """Stored flights as dicts (``where``: an SQL condition)."""
        return self._select(
            f"SELECT * FROM flights {'WHERE ' + where if where else ''} ORDER BY arm, flight_id"
        )

    def runs(self) -> list[dict[str, Any]]:
        """Every run of the command on this store, oldest first, with ``run_seconds``."""
        return self._select(
            "SELECT *, finished_at - started_at AS run_seconds FROM runs ORDER BY started_at"
        )

    def add_scaling(
        self, flights: int, serial: float, ray_per_s: dict[int, float], startup: dict[int, float]
    ) -> None:
        self.db.execute(
            "INSERT INTO scaling VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [
                time.time(),
                socket.gethostname(),
                flights,
                serial,
                ray_per_s[1],
                ray_per_s[2],
                startup[1],
                startup[2],
            ],
        )

    def scaling(self) -> list[dict[str, Any]]:
        """Every scaling measurement kept here, oldest first."""
        return self._select("SELECT * FROM scaling ORDER BY measured_at")

    def source(self) -> str:
        """The campaign file the store was last run from."""
        stored = self.db.execute("SELECT source FROM campaign").fetchall()
        return str(stored[0][0]) if stored else "?"

    def _select(self, query: str) -> list[dict[str, Any]]:
        cursor = self.db.execute(query)
        names = [d[0] for d in cursor.description]
        return [dict(zip(names, values, strict=True)) for values in cursor.fetchall()]


def _plain(value: Any) -> Any:
    """NaN as SQL NULL; numpy scalars as Python's."""
    if value is None:
        return None
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
