"""The vehicle's parameters: PX4's names that clients use, and the inner-loop gains.

Values cross the wire as PARAM_VALUE floats; INT32 parameters use PX4's bytewise
encoding (the int's four bytes reinterpreted as the float), as QGC and MAVSDK expect.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from groundctl.control.types import ConfigError

INT32, REAL32 = 6, 9
"""MAV_PARAM_TYPE_INT32 and MAV_PARAM_TYPE_REAL32."""


def encode_value(value: float, kind: int) -> float:
    """The float that carries ``value`` in PARAM_VALUE / PARAM_SET."""
    if kind == INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_value(wire: float, kind: int) -> float:
    """Inverse of :func:`encode_value`."""
    if kind == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    kind: int
    default: float
    minimum: float
    maximum: float
    description: str


def _p(name: str, kind: int, default: float, lo: float, hi: float, text: str) -> ParamSpec:
    if len(name) > 16:
        raise ValueError(f"parameter name {name!r} is longer than MAVLink's 16 characters")
    return ParamSpec(name, kind, default, lo, hi, text)


AXES = (("R", 0), ("P", 1), ("Y", 2))

PX4_PARAMS: tuple[ParamSpec, ...] = (
    _p("MAV_SYS_ID", INT32, 1, 1, 250, "MAVLink system id"),
    _p("MAV_TYPE", INT32, 2, 0, 30, "vehicle type (2 quadrotor)"),
    _p("SYS_AUTOSTART", INT32, 4001, 0, 9999999, "airframe (4001 generic quadrotor x)"),
    _p("SYS_HITL", INT32, 0, 0, 2, "hardware in the loop"),
    _p("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard loss timeout, s"),
    _p("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard loss action (0 Position … 7 Disarm)"),
    _p(
        "COM_RC_IN_MODE",
        INT32,
        4,
        0,
        4,
        "manual control input (1 joystick: MANUAL_CONTROL; 4 disabled: none here)",
    ),
    _p("COM_RC_LOSS_T", REAL32, 0.5, 0.0, 35.0, "manual control loss timeout, s"),
    _p("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0, "auto-disarm without takeoff, s"),
    _p("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing, s"),
    _p("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, 80.0, "takeoff altitude, m"),
    _p("MPC_XY_CRUISE", REAL32, 5.0, 3.0, 20.0, "cruise speed, m/s"),
    _p("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0, "takeoff climb rate, m/s"),
    _p("MPC_LAND_SPEED", REAL32, 0.7, 0.6, 3.0, "landing descent rate, m/s"),
    _p("MPC_THR_HOVER", REAL32, 0.5, 0.1, 0.8, "hover thrust, normalised"),
    _p("MPC_TILTMAX_AIR", REAL32, 45.0, 20.0, 89.0, "maximum tilt, deg"),
    _p("RTL_RETURN_ALT", REAL32, 2.0, 0.0, 150.0, "return altitude above home, m"),
    _p("EKF2_EV_CTRL", INT32, 0, 0, 15, "external vision: 1 hpos, 2 vpos, 4 vel, 8 yaw"),
    _p("EKF2_EV_DELAY", REAL32, 0.0, 0.0, 300.0, "external vision delay, ms"),
    _p("EKF2_HGT_REF", INT32, 1, 0, 3, "height reference (1 GPS, 3 vision)"),
    _p("MC_ROLL_P", REAL32, 4.0, 0.0, 12.0, "PX4 inner loop: roll P"),
    _p("MC_PITCH_P", REAL32, 4.0, 0.0, 12.0, "PX4 inner loop: pitch P"),
    _p("MC_YAW_P", REAL32, 2.8, 0.0, 5.0, "PX4 inner loop: yaw P"),
    _p("MC_YAW_WEIGHT", REAL32, 0.4, 0.0, 1.0, "PX4 inner loop: yaw weight"),
    _p("MC_ROLLRATE_P", REAL32, 0.15, 0.0, 0.6, "PX4 inner loop: roll rate P"),
    _p("MC_ROLLRATE_I", REAL32, 0.2, 0.0, 1.0, "PX4 inner loop: roll rate I"),
    _p("MC_ROLLRATE_D", REAL32, 0.003, 0.0, 0.01, "PX4 inner loop: roll rate D"),
    _p("MC_PITCHRATE_P", REAL32, 0.15, 0.0, 0.6, "PX4 inner loop: pitch rate P"),
    _p("MC_PITCHRATE_I", REAL32, 0.2, 0.0, 1.0, "PX4 inner loop: pitch rate I"),
    _p("MC_PITCHRATE_D", REAL32, 0.003, 0.0, 0.01, "PX4 inner loop: pitch rate D"),
    _p("MC_YAWRATE_P", REAL32, 0.2, 0.0, 0.6, "PX4 inner loop: yaw rate P"),
    _p("MC_YAWRATE_I", REAL32, 0.1, 0.0, 1.0, "PX4 inner loop: yaw rate I"),
    _p("MC_YAWRATE_D", REAL32, 0.0, 0.0, 0.01, "PX4 inner loop: yaw rate D"),
    _p("SIM_INNER_LOOP", INT32, 0, 0, 2, "inner loop: 0 CFO-MCPCC, 1 IESO-MCPCC, 2 PX4 PID"),
    # Live disturbances (the simulator's, as PX4 SITL's SIM_* are): a mission's
    # disturbance schedule and the console's wind panel set these.
    _p("SIM_MOCAP_ON", INT32, 1, 0, 1, "mocap: 1 streams NatNet frames, 0 stops (camera loss)"),
    _p("SIM_WIND_N", REAL32, 0.0, -20.0, 20.0, "disturbance: constant wind north, m/s"),
    _p("SIM_WIND_E", REAL32, 0.0, -20.0, 20.0, "disturbance: constant wind east, m/s"),
    _p("SIM_WIND_D", REAL32, 0.0, -5.0, 5.0, "disturbance: constant wind down, m/s"),
    _p("SIM_TURB_W20", REAL32, 0.0, 0.0, 30.0, "disturbance: Dryden wind at 20 ft, m/s"),
    _p("SIM_FAN_SPD", REAL32, 0.0, 0.0, 15.0, "disturbance: fan blowing +x, m/s at its aim"),
    _p("SIM_FAN_N", REAL32, 0.0, -50.0, 50.0, "disturbance: fan aim, m north of start (1 m)"),
    _p("SIM_FAN_E", REAL32, 0.0, -50.0, 50.0, "disturbance: fan aim, m east of start"),
    _p("SIM_PLD_MASS", REAL32, 0.0, 0.0, 2.0, "disturbance: slung payload, kg (0 none)"),
    _p("SIM_PLD_LEN", REAL32, 0.15, 0.01, 2.0, "disturbance: slung payload cable, m"),
    *(
        _p(f"SIM_MOT{n}_EFF", REAL32, 1.0, 0.0, 1.0, f"disturbance: motor {n} efficiency")
        for n in (1, 2, 3, 4)
    ),
    *(
        spec
        for axis, _ in AXES
        for spec in (
            _p(
                f"MCPCC_{axis}_K1", REAL32, 16.0, 0.01, 1.0e4, f"attitude MCPCC {axis}: k1 (eq. 40)"
            ),
            _p(
                f"MCPCC_{axis}_K2", REAL32, 16.0, 0.01, 1.0e3, f"attitude MCPCC {axis}: k2 (eq. 40)"
            ),
            _p(f"MCPCC_{axis}_HOD_C", REAL32, 10.0, 0.01, 500.0, f"attitude MCPCC {axis}: HOD3 c"),
            _p(f"MCPCC_{axis}_OBS_W", REAL32, 2.3, 0.01, 500.0, f"attitude MCPCC {axis}: ω_c"),
        )
    ),
)

PARAM_BY_NAME = {p.name: p for p in PX4_PARAMS}

DISTURBANCE_PARAMS = tuple(
    p.name
    for p in PX4_PARAMS
    if p.name.startswith("SIM_") and p.name not in ("SIM_INNER_LOOP", "SIM_MOCAP_ON")
)


class ParamTable:
    """Current values, by name, in the order PARAM_REQUEST_LIST reports them."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self.values = {p.name: p.default for p in PX4_PARAMS}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self.values)

    def names(self) -> list[str]:
        return [p.name for p in PX4_PARAMS]

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def index(self, name: str) -> int:
        return self.names().index(name)

    def spec(self, name: str) -> ParamSpec:
        try:
            return PARAM_BY_NAME[name]
        except KeyError:
            raise ConfigError(f"no parameter {name!r}") from None

    def set(self, name: str, value: float) -> float:
        """Validate and store ``value`` (rounded for INT32); returns the stored value."""
        spec = self.spec(name)
        if not math.isfinite(value):
            raise ConfigError(f"{name} must be finite, got {value!r}")
        if spec.kind == INT32:
            value = float(round(value))
        if not spec.minimum <= value <= spec.maximum:
            raise ConfigError(f"{name} = {value:g} outside [{spec.minimum:g}, {spec.maximum:g}]")
        self.values[name] = value
        return value
