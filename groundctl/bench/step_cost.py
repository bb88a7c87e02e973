"""Per-step cost of every outer-loop controller (µs), measured in closed loop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundctl.bench.design_model import STEADY_WIND, circle, fly_design_model
from groundctl.control.registry import CONTROLLERS


@dataclass(frozen=True)
class StepCost:
    """Timing of one controller's ``step`` over a circle flight under wind."""

    controller: str
    rate_hz: float
    steps: int
    median_us: float
    p99_us: float

    @property
    def budget_fraction(self) -> float:
        """Median step time as a fraction of the loop period."""
        return self.median_us * 1e-6 * self.rate_hz


def measure_step_cost(name: str, steps: int = 10_000, warmup: int = 500) -> StepCost:
    """Fly ``warmup + steps`` ticks; statistics over the last ``steps``."""
    rate = CONTROLLERS[name].rate_hz
    flight = fly_design_model(name, (steps + warmup) / rate, lambda t: STEADY_WIND, circle)
    times = flight.step_ns[warmup:] / 1e3
    return StepCost(
        name, rate, len(times), float(np.median(times)), float(np.percentile(times, 99))
    )


PAPER_NLMPC_S, PAPER_CFO_S = 3.58, 1.68
"""The paper's simulation times for the same run, NLMPC against CFO-MCPCC."""


def format_table(costs: list[StepCost]) -> str:
    """The table ``make bench`` prints."""
    cfo = next((c for c in costs if c.controller == "cfo-mcpcc"), None)
    lines = [
        f"{'controller':<12} {'rate Hz':>8} {'steps':>7} {'median µs':>10} {'p99 µs':>9} "
        f"{'of period':>10} {'vs cfo':>7}",
    ]
    for c in costs:
        ratio = f"{c.median_us / cfo.median_us:6.2f}x" if cfo else "      -"
        lines.append(
            f"{c.controller:<12} {c.rate_hz:8.0f} {c.steps:7d} {c.median_us:10.1f} "
            f"{c.p99_us:9.1f} {c.budget_fraction:9.2%} {ratio:>7}"
        )
    nlmpc = next((c for c in costs if c.controller == "nlmpc"), None)
    if cfo is not None and nlmpc is not None:
        lines.append(
            f"\nNLMPC costs {nlmpc.median_us / cfo.median_us:.2f}× CFO-MCPCC per step here; the "
            f"paper reports {PAPER_NLMPC_S:g} s vs {PAPER_CFO_S:g} s of simulation time "
            f"({PAPER_NLMPC_S / PAPER_CFO_S:.2f}×)."
        )
    return "\n".join(lines)
