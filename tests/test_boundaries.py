"""Who may import whom: groundctl's flight side imports no simulator; the simulator
imports only the shared descriptions (labspec) and groundctl's pure code: the control
library, the flight core (``groundctl.flight``) and the mission and pose types the core
speaks; the flight core does no I/O."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, at the top or inside a function."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_no_groundctl_module_outside_the_bench_imports_the_simulator() -> None:
    offenders = {
        str(path.relative_to(ROOT)): sorted(
            m for m in imported_modules(path) if m.startswith("sim_bridge")
        )
        for path in (ROOT / "groundctl").rglob("*.py")
        if "bench" not in path.relative_to(ROOT).parts
    }
    assert {k: v for k, v in offenders.items() if v} == {}


PURE = ("groundctl.control", "groundctl.flight", "groundctl.mission", "groundctl.mocap.source")
"""groundctl's pure parts: no sockets, no processes, no event loop."""


def test_the_simulator_imports_only_labspec_and_the_pure_parts_of_groundctl() -> None:
    allowed = PURE
    offenders = {}
    for path in (ROOT / "sim_bridge").rglob("*.py"):
        bad = sorted(
            m for m in imported_modules(path)
            if m.startswith("groundctl") and not m.startswith(allowed)
        )  # fmt: skip
        if bad:
            offenders[str(path.relative_to(ROOT))] = bad
    assert offenders == {}


def test_the_flight_core_does_no_io_and_imports_only_pure_parts() -> None:
    """``groundctl.flight`` decides every flight, live and simulated: no clock, no event
    loop, no sockets, no link, no log files of its own."""
    io = ("asyncio", "socket", "threading", "time", "subprocess", "select", "mavsdk",
          "pymavlink", "sim_bridge")  # fmt: skip
    for path in (ROOT / "groundctl" / "flight").rglob("*.py"):
        for module in imported_modules(path):
            assert not module.startswith(io), (path.name, module)
            assert not module.startswith("groundctl") or module.startswith(PURE), (path, module)


def test_labspec_imports_neither_side() -> None:
    for path in (ROOT / "labspec").rglob("*.py"):
        for module in imported_modules(path):
            assert not module.startswith("sim_bridge"), (path, module)
            assert not module.startswith("groundctl") or module.startswith("groundctl.control")


def test_importing_the_flight_side_loads_no_simulator_module() -> None:
    """The same, as Python sees it: importing every flight-side entry point (and what
    they import in turn) leaves no sim_bridge module loaded."""
    code = (
        "import sys\n"
        "import groundctl.runtime.session, groundctl.runtime.flight, groundctl.console.app,\\\n"
        "    groundctl.console.runtime, groundctl.link.vision, groundctl.logs.plots\n"
        "print(sorted(m for m in sys.modules if m.startswith('sim_bridge')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
