"""Trajectory files against analytic curves, and every malformed file refused with its
line and column."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from groundctl.mission.schema import MissionError, parse_mission
from groundctl.mission.trajectory_file import (
    TrajectoryFileError,
    hermite_pieces,
    parse_trajectory,
    polynomial_csv,
    quintic_hermite,
)

RADIUS, RATE, CENTRE = 1.5, 0.8, np.array([0.5, -0.25, -1.2])


def circle(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """A horizontal circle in NED and its derivatives up to the third."""
    c, s = np.cos(RATE * t), np.sin(RATE * t)
    zero = np.zeros_like(t)
    p = np.column_stack([CENTRE[0] + RADIUS * c, CENTRE[1] + RADIUS * s, CENTRE[2] + zero])
    v = np.column_stack([-RADIUS * RATE * s, RADIUS * RATE * c, zero])
    a = np.column_stack([-RADIUS * RATE**2 * c, -RADIUS * RATE**2 * s, zero])
    j = np.column_stack([RADIUS * RATE**3 * s, -RADIUS * RATE**3 * c, zero])
    return p, v, a, j


def csv(header: str, rows: np.ndarray) -> str:
    return header + "\n" + "\n".join(",".join(f"{v:.17g}" for v in row) for row in rows) + "\n"


def worst(trajectory, times: np.ndarray) -> tuple[float, float, float]:
    p, v, a, _ = circle(times)
    refs = [trajectory.at(float(t)) for t in times]
    return (
        float(np.max(np.abs(np.array([r.position for r in refs]) - p))),
        float(np.max(np.abs(np.array([r.velocity for r in refs]) - v))),
        float(np.max(np.abs(np.array([r.acceleration for r in refs]) - a))),
    )


def test_quintic_hermite_matches_both_ends() -> None:
    t = np.array([0.0, 0.7])
    p, v, a = np.array([[1.0], [2.0]]), np.array([[0.5], [-1.0]]), np.array([[3.0], [0.2]])
    (c,) = quintic_hermite(t, p, v, a)
    poly = np.polynomial.Polynomial(c[:, 0])
    for k, (value, rate, accel) in enumerate(zip(p[:, 0], v[:, 0], a[:, 0], strict=True)):
        x = t[k]
        assert poly(x) == pytest.approx(value, abs=1e-12)
        assert poly.deriv()(x) == pytest.approx(rate, abs=1e-12)
        assert poly.deriv(2)(x) == pytest.approx(accel, abs=1e-12)


def test_a_sampled_circle_with_its_derivatives_is_the_circle() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.01, 0.03, 400)]))  # non-uniform
    p, v, a, _ = circle(t)
    header = "t,north,east,down,v_north,v_east,v_down,a_north,a_east,a_down"
    trajectory = parse_trajectory(csv(header, np.column_stack([t, p, v, a])), "circle.csv")
    assert "from the file" in trajectory.derivatives
    between = np.linspace(0.0, t[-1], 3001)
    assert max(worst(trajectory, between)) < 1e-6


def test_a_sampled_circle_of_positions_only_is_a_smooth_fit() -> None:
    rng = np.random.default_rng(4)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.005, 0.012, 1200)]))
    p, *_ = circle(t)
    trajectory = parse_trajectory(csv("t,north,east,down", np.column_stack([t, p])), "p.csv")
    assert "differentiated" in trajectory.derivatives
    inner = np.linspace(0.5, t[-1] - 0.5, 2001)  # the spline's end conditions aside
    dp, dv, da = worst(trajectory, inner)
    assert dp < 1e-6 and dv < 1e-5 and da < 1e-3
    # C²: acceleration is continuous across a sample (no staircase)
    knot = float(t[600])
    before, after = trajectory.at(knot - 1e-9), trajectory.at(knot + 1e-9)
    assert np.max(np.abs(before.acceleration - after.acceleration)) < 1e-5


def test_a_circle_as_polynomials_is_the_circle_in_either_frame() -> None:
    breaks = np.linspace(0.0, 2 * math.pi / RATE, 41)
    p, v, a, j = circle(breaks)
    yaw = np.zeros((len(breaks), 4, 1))
    ned = np.concatenate([np.stack([p, v, a, j], axis=1), yaw], axis=2)
    # ENU: x east, y north, z up; yaw counter-clockwise from x (NED yaw 0 is ENU π/2)
    enu = ned[:, :, [1, 0, 2, 3]] * np.array([1.0, 1.0, -1.0, 1.0])
    enu[:, 0, 3] = math.pi / 2
    for frame, values in (("ned", ned), ("enu", enu)):
        pieces = hermite_pieces(breaks, values)
        text = polynomial_csv(np.diff(breaks), pieces)
        trajectory = parse_trajectory(text, "circle_poly.csv", frame)
        assert trajectory.duration == pytest.approx(breaks[-1])
        assert max(worst(trajectory, np.linspace(0.0, breaks[-1], 2001))) < 1e-6
        assert trajectory.at(1.0).yaw == pytest.approx(0.0, abs=1e-9)
        assert "exact" in trajectory.derivatives


def test_time_scale_slows_the_file() -> None:
    t = np.linspace(0.0, 8.0, 401)
    p, v, a, _ = circle(t)
    header = "t,north,east,down,v_north,v_east,v_down,a_north,a_east,a_down"
    text = csv(header, np.column_stack([t, p, v, a]))
    slow = parse_trajectory(text, "c.csv", time_scale=2.0)
    assert slow.duration == pytest.approx(16.0)
    here, there = slow.at(4.0), parse_trajectory(text, "c.csv").at(2.0)
    assert np.allclose(here.position, there.position)
    assert np.allclose(here.velocity, there.velocity / 2)
    assert np.allclose(here.acceleration, there.acceleration / 4)


GOOD = "t,north,east,down\n0,0,0,-1\n1,1,0,-1\n2,2,0,-1\n"
POLY_ROW = "1.5," + ",".join(["0"] * 32)


@pytest.mark.parametrize(
    ("text", "line", "column", "says"),
    [
        ("t,north,east\n0,0,0\n1,1,0\n", 1, 13, "missing column 'down'"),
        ("t,north,east,down\n0,0,0,-1\n1,1,0,-1\n1,2,0,-1\n", 4, 1, "t must increase"),
        ("t,north,east,down\n0,0,0,-1\n0.5, 1,nan,-1\n", 3, 8, "finite"),
        ("t,north,east,down\n0,0,0,-1\n1,1,0,-1,7\n", 3, 10, "5 columns"),
        ("t,north,east,down\n0,0,0,-1\n1,1,x,-1\n", 3, 5, "not a number"),
        ("t,north,east,down,v_north\n0,0,0,-1,0\n1,1,0,-1,0\n", 1, 26, "'v_east'"),
        ("t,north,east,down,speed\n0,0,0,-1,0\n", 1, 19, "unknown column 'speed'"),
        ("t,north,east,down\n0,0,0,-1\n", 1, 1, "at least 2 samples"),
        ("Duration,x^0\n1,0\n", 1, 13, "33"),
        (f"{POLY_ROW}\n0," + ",".join(["0"] * 32) + "\n", 2, 1, "must last > 0 s"),
        (f"{POLY_ROW}\n" + "1," + ",".join(["0"] * 31) + "\n", 2, 64, "32 columns"),
        (f"{POLY_ROW}\n" + "-1," + ",".join(["0"] * 32) + "\n", 2, 1, "must last > 0 s"),
        ("position,x\n", 1, 1, "unknown header"),
    ],
)
def test_a_malformed_file_is_refused_where_it_is_wrong(
    text: str, line: int, column: int, says: str
) -> None:
    with pytest.raises(TrajectoryFileError) as err:
        parse_trajectory(text, "bad.csv")
    message = str(err.value)
    assert message.startswith(f"bad.csv:{line}:{column}: "), message
    assert says in message


def test_a_mission_flies_a_file_from_where_the_last_segment_ended(tmp_path) -> None:
    (tmp_path / "line.csv").write_text(GOOD)
    mission = parse_mission(
        "[[segment]]\ntype = 'takeoff'\naltitude = 1.0\n"
        "[[segment]]\ntype = 'trajectory'\nfile = 'line.csv'\ntime_scale = 2.0\n"
        "[[segment]]\ntype = 'land'\n",
        str(tmp_path / "m.toml"),
    )
    trajectory = mission.trajectory((0.0, 0.0, 0.0))
    takeoff, flown, _ = trajectory.segments
    # the transfer from the takeoff's end to the file's first point is already there
    assert flown.at(0.0).position == pytest.approx([0.0, 0.0, -1.0])
    assert flown.duration == pytest.approx(4.0)
    assert trajectory.at(takeoff.duration + 2.0).position == pytest.approx([1.0, 0, -1.0])


def test_a_mission_names_the_files_error(tmp_path) -> None:
    (tmp_path / "bad.csv").write_text("t,north,east,down\n0,0,0,-1\n0,1,0,-1\n")
    text = "[[segment]]\ntype = 'trajectory'\nfile = 'bad.csv'\n"
    with pytest.raises(MissionError, match=re.escape("bad.csv:3:1: t: 0 s is not after")):
        parse_mission(text, str(tmp_path / "m.toml"))
    with pytest.raises(MissionError, match="frame: must be one of ned, enu"):
        parse_mission(text + "frame = 'xyz'\n", str(tmp_path / "m.toml"))
    with pytest.raises(MissionError, match="cannot read trajectory"):
        parse_mission(text.replace("bad.csv", "none.csv"), str(tmp_path / "m.toml"))


def test_a_short_transfer_takes_the_time_its_acceleration_needs():
    """2 mm from where the vehicle stands to a file's first point, at 0.5 m/s, would
    take 7.5 ms and ask for 205 m/s²: it takes 76 ms at 2 m/s² instead."""
    from groundctl.mission.trajectory import MOVE_ACCEL, Move

    move = Move.at_speed(np.zeros(3), np.array([0.002, 0.0, 0.0]), 0.5)
    peak = max(abs(move.at(float(t)).acceleration[0])
               for t in np.linspace(0.0, move.duration, 401))  # fmt: skip
    assert peak == pytest.approx(MOVE_ACCEL, rel=1e-3)
    long = Move.at_speed(np.zeros(3), np.array([2.0, 0.0, 0.0]), 0.5)
    assert long.duration == pytest.approx(1.875 * 2.0 / 0.5)  # the speed decides it
