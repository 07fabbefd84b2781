"""Sensor models: mocap-like pose/velocity, altitude sensor, IMU, pad camera/mocap.

Noise comes from :class:`NormalStream`, one per sensor, each drawn from its own child of
the episode's seeded generator, so reading one sensor more often never changes another
sensor or the wind. The SITL samples the mocap, altitude and pad sensors at fixed rates in
its physics loop (independent of when they are read); the IMU is sampled when read.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from aerolearn.core.config import check_range
from aerolearn.core.types import TargetState


@dataclass(frozen=True)
class SensorConfig:
    """Rates, noise (1σ) and latency of the simulated sensors. Zero noise is allowed."""

    mocap_hz: float = 100.0
    mocap_pos_noise_m: float = 0.003  # motion-capture class (Vicon/OptiTrack: mm level)
    mocap_vel_noise_mps: float = 0.01
    mocap_yaw_noise_rad: float = 0.005
    altitude_hz: float = 50.0
    altitude_noise_m: float = 0.01  # lidar/sonar rangefinder class
    imu_accel_noise_mps2: float = 0.05
    imu_gyro_noise_rad_s: float = 0.005
    imu_accel_bias_mps2: float = 0.02  # 1σ of the per-episode constant bias
    imu_gyro_bias_rad_s: float = 0.002
    target_hz: float = 30.0  # camera frame rate
    target_latency_s: float = 0.05
    target_noise_m: float = 0.01
    target_noise_per_m: float = 0.01  # extra σ per metre of range
    target_dropout_prob: float = 0.05  # per frame

    def __post_init__(self) -> None:
        for name in ("mocap_hz", "altitude_hz", "target_hz"):
            check_range(name, getattr(self, name), 1.0, 1000.0,
                        "Hz; motion capture, rangefinders and cameras run at most ~1 kHz")
        for name in ("mocap_pos_noise_m", "mocap_vel_noise_mps", "mocap_yaw_noise_rad",
                     "altitude_noise_m", "imu_accel_noise_mps2", "imu_gyro_noise_rad_s",
                     "imu_accel_bias_mps2", "imu_gyro_bias_rad_s", "target_noise_m",
                     "target_noise_per_m"):
            check_range(name, getattr(self, name), 0.0, 10.0)
        check_range("target_latency_s", self.target_latency_s, 0.0, 1.0)
        check_range("target_dropout_prob", self.target_dropout_prob, 0.0, 1.0)


class NormalStream:
    """Standard normals (and uniforms) drawn in blocks: ~50 ns per value instead of ~1 µs."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def take(self, n: int) -> list[float]:
        """The next ``n`` standard normal values."""
        i = self._i
        if i + n > len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            i = 0
        self._i = i + n
        return self._buf[i:i + n]

    def uniform(self) -> float:
        """A uniform value in (0, 1) from the same stream (through the normal CDF)."""
        return 0.5 * math.erfc(-self.take(1)[0] / math.sqrt(2.0))


def target_measurement(
    cfg: SensorConfig, noise: list[float], vehicle_ned: tuple[float, float, float],
    yaw: float, pad_ned: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Pad centre minus vehicle in the heading frame, with range-dependent noise."""
    dn, de, dd = (pad_ned[0] - vehicle_ned[0], pad_ned[1] - vehicle_ned[1],
                  pad_ned[2] - vehicle_ned[2])
    c, s = math.cos(yaw), math.sin(yaw)
    sig = cfg.target_noise_m + cfg.target_noise_per_m * math.sqrt(dn * dn + de * de + dd * dd)
    return (c * dn + s * de + sig * noise[0], -s * dn + c * de + sig * noise[1],
            dd + sig * noise[2])


class TargetQueue:
    """Camera frames in flight: captured at ``t``, delivered at ``t + latency`` unless dropped.

    :meth:`latest` gives the newest delivered frame (its ``t_s`` is the capture time).
    """

    def __init__(self, cfg: SensorConfig, stream: NormalStream) -> None:
        self._cfg = cfg
        self._stream = stream
        self._pending: deque[TargetState] = deque()
        self._latest: TargetState | None = None

    def capture(self, t_s: float, vehicle_ned: tuple[float, float, float], yaw: float,
                pad_ned: tuple[float, float, float]) -> None:
        """Take a frame now; it is lost with probability ``target_dropout_prob``."""
        noise = self._stream.take(3)
        if self._stream.uniform() < self._cfg.target_dropout_prob:
            return
        rel = target_measurement(self._cfg, noise, vehicle_ned, yaw, pad_ned)
        self._pending.append(TargetState(t_s, rel, True))
        if len(self._pending) > 64:  # never read: keep memory bounded
            self._latest = self._pending.popleft()

    def latest(self, now_s: float) -> TargetState | None:
        """Newest frame delivered by ``now_s``; None before the first one."""
        lat = self._cfg.target_latency_s
        pending = self._pending
        while pending and pending[0].t_s + lat <= now_s + 1e-9:
            self._latest = pending.popleft()
        return self._latest
