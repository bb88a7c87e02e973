"""What the inner loop measures (DESIGN 5.3): the attitude and body rates it flies on,
as a flight controller's IMU and estimator deliver them — white gyro noise, attitude
noise and a fixed estimator lag — while the physics and the logged truth stay exact.

Off by default (every field zero: the loop reads the true state). The sampler keeps
the lag line and draws the noise; the compiled :func:`sense` applies one step of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundctl.control.jit import compiled
from groundctl.control.types import ConfigError, Vec

SIH_GYRO_NOISE = (0.14, 0.07, 0.03)
"""rad/s per sample, roll/pitch/yaw: PX4 SIH's gyro noise while thrusting (sih.cpp
``reconstruct_sensors_signals``, after Bulka & Nahon, ICRA 2018)."""

SENSED_SIZE = 7
"""Quaternion (body → world) and body rates, as the inner loop reads them."""


@dataclass(frozen=True)
class InnerSensors:
    """The inner loop's measurement errors; ``seed`` with the simulation's own seed."""

    gyro_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """rad/s, 1σ per sample and axis (body x, y, z), white."""
    attitude_noise_deg: float = 0.0
    """°, 1σ per sample and axis of a small rotation applied to the lagged attitude."""
    lag: float = 0.0
    """s, the age of the attitude and rates the loop reads (rounded to its steps)."""
    seed: int = 0

    def __post_init__(self) -> None:
        values = tuple(self.gyro_noise)
        if len(values) != 3 or not all(
            isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 10.0 for v in values
        ):
            raise ConfigError(
                f"inner sensors gyro_noise must be 3 values in [0, 10] rad/s, got {values!r}"
            )
        if not (math.isfinite(self.attitude_noise_deg) and 0.0 <= self.attitude_noise_deg <= 10.0):
            raise ConfigError(
                f"inner sensors attitude_noise_deg must be in [0, 10], got "
                f"{self.attitude_noise_deg!r}"
            )
        if not (math.isfinite(self.lag) and 0.0 <= self.lag <= 0.2):
            raise ConfigError(f"inner sensors lag must be in [0, 0.2] s, got {self.lag!r}")

    @property
    def active(self) -> bool:
        return any(v > 0.0 for v in self.gyro_noise) or self.attitude_noise_deg > 0 or self.lag > 0


def sense(x: Vec, history: Vec, head: Vec, noise: Vec, out: Vec) -> None:
    """Write what the loop reads this step into ``out`` (quaternion, rates): the true
    state ``x`` (quadrotor layout) of ``history.shape[0] − 1`` steps ago, its attitude
    turned by the small angles ``noise[3:6]`` (rad) and its rates offset by
    ``noise[0:3]``. ``history`` is the lag line (rows of :data:`SENSED_SIZE`), ``head[0]``
    its next slot and ``head[1]`` how many rows hold a past state."""
    n = history.shape[0]
    i = int(head[0])
    for k in range(4):
        history[i, k] = x[6 + k]
    for k in range(3):
        history[i, 4 + k] = x[10 + k]
    if head[1] < n:
        head[1] += 1.0
    head[0] = float((i + 1) % n)
    # the oldest row held; before the line has filled, the oldest state there is
    j = (i + 1) % n if head[1] >= n else (i + 1 - int(head[1]) + n) % n
    w, a, b, c = history[j, 0], history[j, 1], history[j, 2], history[j, 3]
    hx, hy, hz = 0.5 * noise[3], 0.5 * noise[4], 0.5 * noise[5]
    qw = w - a * hx - b * hy - c * hz
    qx = w * hx + a + b * hz - c * hy
    qy = w * hy - a * hz + b + c * hx
    qz = w * hz + a * hy - b * hx + c
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    out[0], out[1], out[2], out[3] = qw / norm, qx / norm, qy / norm, qz / norm
    for k in range(3):
        out[4 + k] = history[j, 4 + k] + noise[k]


sense_compiled = compiled(sense)
"""Compiled :func:`sense`."""


class SensorSampler:
    """The lag line and the noise draws of one flight's :class:`InnerSensors`."""

    def __init__(self, sensors: InnerSensors, rate_hz: float, seed: int) -> None:
        self.sensors = sensors
        steps = round(sensors.lag * rate_hz)
        self.history = np.zeros((steps + 1, SENSED_SIZE))
        self.head = np.zeros(2)
        self.rng = np.random.default_rng([sensors.seed, seed, 0x5E45])
        self.sigma = np.concatenate(
            [np.asarray(sensors.gyro_noise, dtype=np.float64),
             np.full(3, math.radians(sensors.attitude_noise_deg))]
        )  # fmt: skip

    def noise(self, count: int) -> Vec:
        """``count`` rows of (gyro x, y, z in rad/s, attitude x, y, z in rad)."""
        if not self.sensors.active:
            return np.zeros((count, 6))
        draws: Vec = self.rng.standard_normal((count, 6)) * self.sigma
        return draws
