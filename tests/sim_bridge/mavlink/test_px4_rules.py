"""PX4's rules, pure: mode encoding, parameter encoding, the commander, setpoints."""

import math

import numpy as np
import pytest

from groundctl.control.types import ConfigError
from labspec.px4_params import INT32, REAL32, ParamTable, decode_value, encode_value
from labspec.ranges import OutOfRangeError
from sim_bridge.mavlink import modes
from sim_bridge.mavlink.commander import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    Commander,
    Health,
)
from sim_bridge.mavlink.setpoints import (
    ATTITUDE_IGNORE,
    THROTTLE_IGNORE,
    THRUST_BODY_SET,
    SetpointError,
    attitude_target,
    position_target,
)

ON_GROUND = Health(local_position_valid=True, tilt_deg=0.0, landed=True)


def test_custom_mode_and_base_mode_as_px4_sends_them():
    assert modes.OFFBOARD_MODE.custom_mode == 0x00060000
    assert modes.HOLD.custom_mode == 0x03040000
    assert modes.FlightMode.from_custom_mode(0x06040000) == modes.LAND
    flags = modes.HOLD.base_mode(armed=True)
    assert flags & modes.SAFETY_ARMED and flags & modes.CUSTOM_MODE_ENABLED
    for mode in (modes.HOLD, modes.OFFBOARD_MODE):  # MAVProxy needs all three to decode
        assert mode.base_mode(False) & 0b11100 == modes.AUTO_ENABLED | modes.GUIDED_ENABLED | 16
    assert modes.POSITION.base_mode(False) & modes.MANUAL_INPUT_ENABLED


def test_int32_parameters_use_bytewise_encoding():
    wire = encode_value(4001, INT32)
    assert wire != 4001.0 and decode_value(wire, INT32) == 4001
    assert encode_value(2.5, REAL32) == 2.5
    table = ParamTable()
    assert table["MIS_TAKEOFF_ALT"] == 2.5 and table["COM_OF_LOSS_T"] == 1.0
    assert table.set("COM_OBL_RC_ACT", 4.4) == 4.0
    with pytest.raises(ConfigError, match=r"outside \[0, 60\]"):
        table.set("COM_OF_LOSS_T", 100.0)
    with pytest.raises(ConfigError, match="no parameter 'NOPE'"):
        table.set("NOPE", 1.0)
    with pytest.raises(ConfigError, match="must be finite"):
        table.set("MPC_THR_HOVER", math.nan)
    assert all(len(name) <= 16 for name in table.names())


def test_offboard_needs_a_recent_setpoint_and_falls_back_on_loss():
    c = Commander(ParamTable())
    assert c.request_mode(modes.OFFBOARD_MODE, 0.0, ON_GROUND) == TEMPORARILY_REJECTED
    assert "Offboard" in c.messages[-1][1]
    c.offboard_signal(1.0)
    assert c.request_mode(modes.OFFBOARD_MODE, 1.5, ON_GROUND) == ACCEPTED
    assert c.arm(1.5, ON_GROUND, force=False) == ACCEPTED
    c.update(1.9, landed=False)
    assert c.mode == modes.OFFBOARD_MODE
    c.update(2.01, landed=False)  # 1.01 s after the last setpoint
    assert c.mode == modes.HOLD  # Position needs RC, so Hold
    assert any("offboard signal lost" in text for _, text in c.messages)


def test_offboard_loss_action_land_and_disarm():
    params = ParamTable({"COM_OBL_RC_ACT": 4})
    c = Commander(params)
    c.offboard_signal(0.0)
    c.request_mode(modes.OFFBOARD_MODE, 0.0, ON_GROUND)
    c.arm(0.0, ON_GROUND, force=False)
    c.update(0.5, landed=False)
    c.update(1.2, landed=False)
    assert c.mode == modes.LAND
    params.set("COM_OBL_RC_ACT", 7)
    c.set_mode(modes.OFFBOARD_MODE)
    c.update(1.3, landed=False)
    assert not c.armed


def test_arming_checks_and_automatic_disarms():
    c = Commander(ParamTable())
    no_position = Health(local_position_valid=False, tilt_deg=40.0, landed=True)
    assert c.arm(0.0, no_position, force=False) == DENIED
    assert "no valid local position" in c.messages[-1][1] and "tilted 40" in c.messages[-1][1]
    assert c.arm(0.0, no_position, force=True) == ACCEPTED
    c.update(9.9, landed=True)
    assert c.armed
    c.update(10.1, landed=True)  # COM_DISARM_PRFLT = 10 s without a takeoff
    assert not c.armed and "no takeoff" in c.messages[-1][1]
    c.arm(20.0, ON_GROUND, force=False)
    c.update(21.0, landed=False)
    assert c.disarm(21.0, landed=False, force=False) == DENIED
    c.update(30.0, landed=True)
    c.update(31.9, landed=True)
    assert c.armed
    c.update(32.1, landed=True)  # COM_DISARM_LAND = 2 s after touchdown
    assert not c.armed


def test_modes_needing_manual_control_or_a_mission_are_rejected():
    c = Commander(ParamTable())
    assert c.request_mode(modes.POSITION, 0.0, ON_GROUND) == TEMPORARILY_REJECTED
    assert c.request_mode(modes.FlightMode(modes.MANUAL), 0.0, ON_GROUND) == TEMPORARILY_REJECTED
    assert c.request_mode(modes.MISSION, 0.0, ON_GROUND) == TEMPORARILY_REJECTED
    assert c.request_mode(modes.FlightMode(99, 0), 0.0, ON_GROUND) == DENIED
    assert c.request_mode(modes.LAND, 0.0, ON_GROUND) == ACCEPTED


def test_a_joystick_makes_the_manual_modes_possible_and_its_loss_is_a_failsafe():
    """MANUAL_CONTROL counts where COM_RC_IN_MODE takes a joystick; lost for
    COM_RC_LOSS_T in a manual mode, PX4 holds."""
    c = Commander(ParamTable({"COM_RC_IN_MODE": 1}))
    c.manual_signal(0.0)
    assert c.request_mode(modes.POSITION, 0.1, ON_GROUND) == ACCEPTED
    c.arm(0.1, ON_GROUND, force=False)
    c.update(0.4, landed=False)
    assert c.mode == modes.POSITION
    c.update(0.6, landed=False)  # 0.6 s after the last input: COM_RC_LOSS_T is 0.5
    assert c.mode == modes.HOLD and any("manual control lost" in m for _, m in c.messages)
    ignored = Commander(ParamTable())  # COM_RC_IN_MODE 4: inputs disabled
    ignored.manual_signal(0.0)
    assert ignored.request_mode(modes.POSITION, 0.1, ON_GROUND) == TEMPORARILY_REJECTED


def test_after_landing_px4_returns_to_the_mode_land_came_from():
    """As PX4 SITL does: a Land from OFFBOARD ends, disarmed, in OFFBOARD (where the next
    arming is refused); from Hold, in Hold."""
    for before in (modes.OFFBOARD_MODE, modes.HOLD):
        c = Commander(ParamTable())
        c.offboard_signal(0.0)
        c.request_mode(before, 0.0, ON_GROUND)
        c.arm(0.0, ON_GROUND, force=False)
        c.offboard_signal(0.9)
        c.update(1.0, landed=False)
        c.request_mode(modes.LAND, 1.0, ON_GROUND)
        c.update(1.1, landed=True)
        c.update(3.2, landed=True)  # COM_DISARM_LAND after touchdown
        assert not c.armed and c.mode == before


def test_attitude_target_follows_px4s_type_mask():
    q = [math.cos(0.1), math.sin(0.1), 0.0, 0.0]
    t = attitude_target(0b111, q, [0, 0, 0], 0.6, [0, 0, 0])
    assert t.thrust == 0.6 and t.proof_of_life and t.attitude is not None
    np.testing.assert_allclose(t.attitude, q)
    t = attitude_target(0b111 | THRUST_BODY_SET, q, [0, 0, 0], 0.0, [0, 0, -0.4])
    assert t.thrust == pytest.approx(0.4)
    t = attitude_target(0b111 | THROTTLE_IGNORE, q, [0, 0, 0], 0.6, [0, 0, 0])
    assert t.thrust is None and not t.proof_of_life  # PX4 PR #27627
    t = attitude_target(ATTITUDE_IGNORE, q, [0.1, 0.2, 0.3], 0.5, [0, 0, 0])
    assert t.attitude is None
    np.testing.assert_allclose(t.body_rates, [0.1, 0.2, 0.3])
    for bad, text in [
        (([math.nan, 0, 0, 0], 0.5), "quaternion norm nan"),
        (([0.0, 0.0, 0.0, 0.0], 0.5), "quaternion norm 0 outside"),
        ((q, 1.5), "thrust 1.5 outside"),
        ((q, math.nan), "thrust nan outside"),
    ]:
        with pytest.raises(OutOfRangeError, match=text):
            attitude_target(0b111, bad[0], [0, 0, 0], bad[1], [0, 0, 0])
    with pytest.raises(OutOfRangeError, match="body rate 1e\\+03 outside"):
        attitude_target(ATTITUDE_IGNORE, q, [1e3, 0, 0], 0.5, [0, 0, 0])
    assert attitude_target(0b111, q, [0, 0, 0], 1.0 + 5e-7, [0, 0, 0]).thrust == 1.0


def test_position_target_masks_and_frames():
    values = [1.0, 2.0, -3.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    t = position_target(0b110111111000, 1, values, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(t.position, [1.0, 2.0, -3.0])
    assert t.velocity is None and t.yaw is None
    body = position_target(0b110111000111, 8, values, 0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(body.velocity, [0.0, 0.5, 0.0], atol=1e-12)  # forward = east
    with pytest.raises(SetpointError, match="frame 3 unsupported"):
        position_target(0, 3, values, 0.0, 0.0, 0.0)
    with pytest.raises(OutOfRangeError, match="position inf outside"):
        position_target(0b110111111000, 1, [math.inf, *values[1:]], 0.0, 0.0, 0.0)
    with pytest.raises(OutOfRangeError, match="position 1e\\+09 outside"):
        position_target(0b110111111000, 1, [1e9, *values[1:]], 0.0, 0.0, 0.0)
    with pytest.raises(OutOfRangeError, match="velocity 500 outside"):
        position_target(0b110111000111, 1, [0, 0, 0, 500.0, 0, 0, 0, 0, 0], 0.0, 0.0, 0.0)
