"""Vehicle presets (paper Table 1), power coefficients (Table 4) and TOML vehicles."""

import math

import pytest

from groundctl.control.types import ConfigError, G
from labspec.vehicle import PRESETS, load_vehicle


def test_presets_are_the_papers_airframes_hovering_mid_throttle():
    std, tunnel = PRESETS["standard"], PRESETS["wind-tunnel"]
    assert (std.mass, std.arm_length, std.inertia) == (2.125, 0.225, (0.02145, 0.02145, 0.03223))
    assert (tunnel.mass, tunnel.arm_length, tunnel.inertia) == (
        1.072,
        0.1,
        (0.0039, 0.0039, 0.0059),
    )
    for v in (std, tunnel):
        assert 0.4 <= v.hover_throttle <= 0.6
        assert v.known_model().hover_thrust == pytest.approx(v.mass * G / v.max_thrust)


def test_standard_vehicle_makes_table_4_cfo_coefficients_physically_exact():
    eps_t, eps_x, eps_y, eps_z = PRESETS["standard"].exact_power_coefficients()
    assert eps_t == pytest.approx(0.026, rel=1e-9)
    assert eps_x == eps_y == pytest.approx(0.163, rel=5e-3)
    assert eps_z == pytest.approx(1.229, rel=1e-9)


def test_vehicle_from_toml(tmp_path):
    path = tmp_path / "x500.toml"
    path.write_text(
        "[vehicle]\nmass = 2.0\ninertia = [0.02, 0.02, 0.04]\narm_length = 0.25\n"
        "thrust_coefficient = 8.54858e-6\nmoment_coefficient = 1.368e-7\n"
        "max_rotor_speed = 1000.0\nbody_drag = [0.02, 0.02, 0.05]\n"
    )
    v = load_vehicle(str(path))
    assert v.name == "x500" and v.inertia == (0.02, 0.02, 0.04)
    assert v.max_thrust == pytest.approx(4 * 8.54858)
    assert v.yaw_moment_ratio == pytest.approx(0.016, rel=1e-3)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("mass = -1.0", "mass must be > 0"),
        ("inertia = [0.02, 0.0, 0.04]", "inertia must be > 0"),
        ("inertia = [0.02, 0.04]", "inertia needs 3 values"),
        ("colour = 'red'", r"unknown vehicle field\(s\) \['colour'\]"),
        ("mass = nan", "mass must be a finite number"),
        ("max_rotor_speed = 300.0", "cannot hover"),
    ],
)
def test_bad_vehicle_files_name_the_field(tmp_path, body, message):
    fields = {
        "mass": "mass = 2.0",
        "inertia": "inertia = [0.02, 0.02, 0.04]",
        "arm_length": "arm_length = 0.25",
        "thrust_coefficient": "thrust_coefficient = 8.5e-6",
        "moment_coefficient": "moment_coefficient = 1.4e-7",
        "max_rotor_speed": "max_rotor_speed = 1000.0",
    }
    key = body.split("=")[0].strip()
    fields[key] = body
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(fields.values()) + "\n")
    with pytest.raises(ConfigError, match=message) as err:
        load_vehicle(str(path))
    assert str(path) in str(err.value)


def test_missing_field_and_broken_toml_are_reported(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text("mass = 2.0\n")
    with pytest.raises(ConfigError, match="missing vehicle field"):
        load_vehicle(str(path))
    path.write_text("mass = = 2\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(str(path))
    with pytest.raises(ConfigError, match="neither a preset"):
        load_vehicle(str(tmp_path / "absent.toml"))


def test_hover_throttle_matches_rotor_model():
    v = PRESETS["standard"]
    omega = v.max_rotor_speed * math.sqrt(v.hover_throttle)
    assert 4 * v.thrust_coefficient * omega**2 == pytest.approx(v.mass * G)
