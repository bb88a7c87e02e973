"""PX4 parameters for a motion-capture lab: EKF2 on external vision alone.

The same table sets up PX4 SITL (as ``PX4_PARAM_*`` at start, by ``sim-bridge px4-lab``)
and a real vehicle (``groundctl lab-params --connect URL`` sets them over MAVLink,
``--write FILE`` saves them as a QGroundControl parameter file). PX4 then needs
VISION_POSITION_ESTIMATE at >= 30 Hz (groundctl forwards mocap at 50) and a
SET_GPS_GLOBAL_ORIGIN once (groundctl sends it) before it has a local position, will
arm, or can hold and land.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LabParameter:
    name: str
    value: float
    integer: bool
    why: str
    reboot: bool = False
    """PX4 reads it at start only."""


VISION_LAB: tuple[LabParameter, ...] = (
    LabParameter("EKF2_EV_CTRL", 15, True, "fuse vision position (horizontal, vertical) and yaw"),
    LabParameter("EKF2_HGT_REF", 3, True, "height reference: vision"),
    LabParameter("EKF2_GPS_CTRL", 0, True, "no GPS indoors"),
    LabParameter("EKF2_BARO_CTRL", 0, True, "no barometer height: vision is the reference"),
    LabParameter("EKF2_MAG_TYPE", 5, True, "no magnetometer fusion: yaw comes from vision"),
    LabParameter("SYS_HAS_MAG", 0, True, "no magnetometer required for arming", reboot=True),
    LabParameter("EKF2_EV_DELAY", 10.0, False, "ms from exposure to arrival (mocap + link)"),
    LabParameter("EKF2_EVP_NOISE", 0.01, False, "m, vision position noise floor"),
    LabParameter("EKF2_EVA_NOISE", 0.02, False, "rad, vision angle noise floor"),
    LabParameter("EKF2_EV_NOISE_MD", 0, True, "noise from the message, parameters as floor"),
    LabParameter("COM_ARM_WO_GPS", 1, True, "arming without GPS"),
)


def qgc_parameter_file(system_id: int = 1, component_id: int = 1) -> str:
    """The table as a QGroundControl ``.params`` file (Vehicle Setup → Parameters →
    Tools → Load from file); MAVLink types 6 = INT32, 9 = REAL32."""
    lines = [
        "# PX4 parameters for a motion-capture lab (EKF2 on external vision alone),",
        "# written by groundctl lab-params. Reboot the vehicle after loading.",
        "# Vehicle-Id\tComponent-Id\tName\tValue\tType",
    ]
    for p in VISION_LAB:
        value = str(int(p.value)) if p.integer else f"{p.value:.6g}"
        lines.append(f"# {p.why}")
        lines.append(f"{system_id}\t{component_id}\t{p.name}\t{value}\t{6 if p.integer else 9}")
    return "\n".join(lines) + "\n"
