"""``groundctl fly --trajectory FILE --sim``: a trajectory file flown on its own, the
guard from its extent; ``--preflight`` before it, and a reference over the vehicle's
limits refused before arming."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from groundctl.mission.trajectory_file import hermite_pieces, polynomial_csv
from tests.e2e.test_fly import finish, flight_folders, groundctl

ROOT = Path(__file__).resolve().parents[2]
CIRCLE = ROOT / "missions" / "circle.toml"
PX4_LOOP = ["--inner", "px4", "--vehicle", "px4-sih", "--model",
            str(ROOT / "missions" / "vehicles" / "sim-bridge-px4-sih.toml")]  # fmt: skip
"""sim-bridge's PX4 loop on PX4 SIH's airframe, with its identified vehicle file."""


def ellipse_polynomials(folder: Path, period: float) -> Path:
    """One lap of a 1.0 × 0.6 m ellipse at 1.2 m up, in Crazyswarm's frame (x east,
    y north, z up; yaw π/2 faces north), as uav_trajectories writes it."""
    w = 2 * math.pi / period
    t = np.linspace(0.0, period, 13)
    c, s, zero = np.cos(w * t), np.sin(w * t), np.zeros_like(t)
    x = [c - 1, -w * s, -(w**2) * c, w**3 * s]
    y = [0.6 * s, 0.6 * w * c, -0.6 * w**2 * s, -0.6 * w**3 * c]
    z = [zero + 1.2, zero, zero, zero]
    yaw = [zero + math.pi / 2, zero, zero, zero]
    values = np.stack([np.stack(axis, axis=1) for axis in (x, y, z, yaw)], axis=2)
    path = folder / "ellipse.csv"
    path.write_text(polynomial_csv(np.diff(t), hermite_pieces(t, values)))
    return path


def test_a_polynomial_file_flies_with_the_preflight_beside_it(tmp_path: Path) -> None:
    path = ellipse_polynomials(tmp_path, 12.0)
    args = ["--trajectory", str(path), str(CIRCLE), "--sim", *PX4_LOOP,
            "--preflight", "--preflight-flights", "4", "--log-dir", str(tmp_path / "logs"),
            "--json", str(tmp_path / "m.json")]  # fmt: skip
    code, out, err = finish(groundctl(*args, cwd=ROOT), timeout=400)
    assert code == 0, f"{out}\n{err[-3000:]}"
    assert "guard: geofence [-1.60, -3.00, -2.20]..[1.60, 1.00, 0.50] NED m" in err
    assert "preflight cfo-mcpcc: P(lost control) 0.000" in err
    assert "feasibility (the reference against the vehicle's limits):" in err
    assert "ellipse.csv: 12 polynomial pieces over 12.0 s in frame enu" in err
    (metrics,) = json.loads((tmp_path / "m.json").read_text())
    assert metrics["completed"] and metrics["rmse_m"] < 0.03
    assert 0 < metrics["preflight_rmse_p50_m"] <= metrics["preflight_rmse_p95_m"]
    assert math.isfinite(metrics["predicted_rmse_m"])
    p50, p95 = metrics["preflight_rmse_p50_m"], metrics["preflight_rmse_p95_m"]
    assert f"{p50:.4f}/{p95:.4f}" in out  # the table: predicted beside flown
    (folder,) = flight_folders(tmp_path / "logs")
    ticks = np.genfromtxt(folder / "ticks.csv", delimiter=",", names=True)
    # the file's ENU ellipse flown in NED: north is its y, east its x
    flying = (ticks["t"] > 6.0) & (ticks["t"] < 16.0)
    assert ticks["ref_y"][flying].min() < -1.9 and ticks["ref_x"][flying].max() > 0.55
    assert ticks["ref_x"][flying].min() < -0.55 and ticks["ref_y"][flying].max() < 0.01


def test_a_trajectory_over_the_thrust_limit_is_refused_before_arming(tmp_path: Path) -> None:
    # the ellipse in 3 s: 4.4 m/s² of centripetal acceleration needs 0.54 of T_max (hover
    # 0.49) and 24° of tilt (within 70 % of 40°): over a thrust limit of 0.52 only
    path = ellipse_polynomials(tmp_path, 3.0)
    mission = tmp_path / "strict.toml"
    mission.write_text(CIRCLE.read_text().replace("[guard]\n", "[guard]\nmax_thrust = 0.52\n"))
    args = ["--trajectory", str(path), str(mission), "--sim", *PX4_LOOP,
            "--log-dir", str(tmp_path / "logs")]  # fmt: skip
    code, out, err = finish(groundctl(*args, cwd=ROOT), timeout=200)
    assert code == 2, f"{out}\n{err[-3000:]}"
    assert "Refused before arming: the reference is over the vehicle's limits: thrust" in err
    assert "--force flies anyway" in err
    (folder,) = flight_folders(tmp_path / "logs")
    assert "arm: accepted" not in (folder / "events.log").read_text()


def test_preflight_refuses_above_the_loss_it_is_allowed(tmp_path: Path) -> None:
    path = ellipse_polynomials(tmp_path, 2.0)  # 9.9 m/s²: more than the loop can follow
    args = ["--trajectory", str(path), str(CIRCLE), "--sim", *PX4_LOOP,
            "--preflight", "--preflight-flights", "3", "--force",
            "--log-dir", str(tmp_path / "logs")]  # fmt: skip
    code, out, err = finish(groundctl(*args, cwd=ROOT), timeout=200)
    assert code == 2, f"{out}\n{err[-3000:]}"
    assert "lost control in more than 1.0% of the preflight flights" in err
    assert not (tmp_path / "logs").exists()  # nothing was connected, let alone armed
