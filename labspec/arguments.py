"""argparse types for the numbers both command lines take: a value that is not a number,
not finite, or outside its range is a usage error naming the range (argparse prints it
after the option's name and exits 2), never a traceback from deeper down."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number(
    low: float = -math.inf, high: float = math.inf, *, above: bool = False
) -> Callable[[str], float]:
    """A finite float in ``[low, high]`` (``(low, high]`` with ``above``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        inside = (value > low if above else value >= low) and value <= high
        if not (math.isfinite(value) and inside):
            raise argparse.ArgumentTypeError(f"{text} is outside {_interval(low, high, above)}")
        return value

    return parse


def whole(low: int = 0, high: int | None = None) -> Callable[[str], int]:
    """An integer in ``[low, high]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(
                f"{value} is outside {_interval(low, math.inf if high is None else high, False)}"
            )
        return value

    return parse


POSITIVE = number(0.0, above=True)
NON_NEGATIVE = number(0.0)
PORT = whole(1, 65535)
SEED = whole(0, 2**32 - 1)


def _interval(low: float, high: float, above: bool) -> str:
    def shown(v: float) -> str:
        return f"{v:g}" if math.isfinite(v) else ("∞" if v > 0 else "-∞")

    return (
        f"{'(' if above else '['}{shown(low)}, {shown(high)}{']' if math.isfinite(high) else ')'}"
    )
