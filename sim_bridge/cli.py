"""``sim-bridge``: the simulated PX4 vehicle's command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sim-bridge`` console script."""
    parser = argparse.ArgumentParser(
        prog="sim-bridge",
        description="A simulated PX4 quadrotor speaking MAVLink, with mocap emission. "
        "Its dynamics (issue 3) and MAVLink endpoint (issue 4) are not built yet: "
        "this release ships the control library and the paper's design models only.",
    )
    parser.parse_args(argv)
    print(
        "sim-bridge: the MAVLink vehicle is not available in this release (see README, 'Status')",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())
