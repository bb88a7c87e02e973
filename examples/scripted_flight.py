"""A scripted flight, as labs script Crazyswarm: take off, a circle, a trajectory from
samples made here, a polynomial file, hover, land — each call returns when it is done,
the whole script one flight through groundctl's flight core, gates and guard, logged in
one folder (docs/scripting.md).

    .venv/bin/python examples/scripted_flight.py            # sim-bridge in loopback
    .venv/bin/python examples/scripted_flight.py --connect udpin://127.0.0.1:14540 \\
        --mocap natnet://127.0.0.1 --model missions/vehicles/px4-sih.toml
"""

from __future__ import annotations

import argparse

import numpy as np

from groundctl.api import connect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default=None, help="MAVSDK URL (default: sim-bridge)")
    parser.add_argument("--mocap", default="natnet://127.0.0.1")
    parser.add_argument("--model", default=None, help="vehicle file")
    parser.add_argument("--log-dir", default="logs")
    args = parser.parse_args()
    sim = args.connect is None
    with connect(args.connect, args.mocap, sim=sim, mission="missions/circle.toml",
                 model=args.model, log_dir=args.log_dir) as drone:  # fmt: skip
        drone.takeoff(1.0)
        drone.circle(radius=0.6, speed=0.5)
        # a line out and back along east, sampled at 10 Hz: (t, positions)
        t = np.linspace(0.0, 6.0, 61)
        east = 0.5 * np.sin(np.pi * t / 6.0) ** 2
        positions = np.column_stack([0 * t, east, -1.0 + 0 * t])
        drone.trajectory((t, positions))
        drone.hover(1.0)
        result = drone.land()
    print(f"{result.outcome.summary}: RMSE {result.metrics['rmse_m']:.4f} m, log {result.folder}")


if __name__ == "__main__":
    main()
