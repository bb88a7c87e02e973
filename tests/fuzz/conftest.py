"""The fuzz and fault suite: bounded for `make test` (FUZZ_DATAGRAMS, FUZZ_KILLS), the
full run behind `make fuzz`. Every test adds its figures to FIGURES; they are printed at
the end of the run, the figures the README's reliability section quotes."""

from __future__ import annotations

import os

import pytest

from tests.e2e.conftest import start_bridge  # noqa: F401 (a fixture)

DATAGRAMS = int(os.environ.get("FUZZ_DATAGRAMS", "6000"))
"""Datagrams each way: `make fuzz` sends 100,000."""
KILLS = int(os.environ.get("FUZZ_KILLS", "3"))
"""SIGKILLs of a flying groundctl: `make fuzz` kills 20."""
FIGURES: list[str] = []


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if FIGURES:
        terminalreporter.section("fuzz and fault figures")
        for line in FIGURES:
            terminalreporter.write_line(line)


def rss_mb(pid: int | str = "self") -> float:
    """Resident set size of a process, MB."""
    with open(f"/proc/{pid}/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")
