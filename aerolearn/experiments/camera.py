"""The pad camera over a fleet: what the daemon's controllers see of the pad, batched.

:class:`CameraFleet` wraps a :class:`~aerolearn.experiments.evaluate.Fleet` (the batched
SITL) and replaces the truth pad offset in its observations with the in-process SITL's
camera model (:mod:`sitl.world.sensors`): a frame every 1/``target_hz`` s, taken from the
vehicle's true pose, with per-axis noise σ = ``target_noise_m`` + ``target_noise_per_m`` ×
range, lost with probability ``target_dropout_prob``, delivered ``target_latency_s`` after
capture. The controllers see the newest delivered frame, as the daemon's intake keeps it;
a vehicle whose newest frame is older than ``stale_s`` (the daemon's ``[telemetry]
stale_s``) is held (zero velocity), as the daemon does. Frames are captured between ticks
at their own instants (the fleet is stepped in pieces to each capture time).

Each episode starts with one frame of the start hover, captured ``latency`` before t = 0
(the vehicle hovered there before the episode). Noise and dropouts come from this
wrapper's own seeded generator: the flight's wind stream is untouched.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from aerolearn.core.types import LandingOutcome
from aerolearn.experiments.evaluate import Fleet, Observations
from sitl.world.sensors import SensorConfig

Arr = NDArray[np.float64]


class CameraFleet:
    """A :class:`Fleet` whose observations carry the camera's pad offset (module doc)."""

    def __init__(self, inner: Fleet, sensors: SensorConfig, *, seed: int, stale_s: float
                 ) -> None:
        self.inner, self.cfg, self.stale_s = inner, sensors, float(stale_s)
        self._rng = np.random.default_rng([int(seed), 0xCA3E])
        self._t_req = 0.0
        self._k = 1  # next frame index (frame k at k / target_hz)
        self._pending: deque[tuple[float, Arr, NDArray[np.bool_]]] = deque()
        obs = inner.observe()
        n = inner.n
        self._rel = self._measure(obs)
        self._t_frame = np.full(n, -sensors.target_latency_s)
        self.stale_ticks = np.zeros(n, dtype=np.int64)
        self.ticks = np.zeros(n, dtype=np.int64)

    @property
    def n(self) -> int:
        return self.inner.n

    @property
    def done(self) -> NDArray[np.bool_]:
        return self.inner.done

    def _measure(self, obs: Observations) -> Arr:
        rel = obs.pad_rel_heading_m
        sig = self.cfg.target_noise_m + self.cfg.target_noise_per_m * np.linalg.norm(rel, axis=1)
        return np.asarray(rel + sig[:, None] * self._rng.standard_normal(rel.shape))

    def _capture(self, t_s: float) -> None:
        rel = self._measure(self.inner.observe())
        kept = self._rng.random(self.n) >= self.cfg.target_dropout_prob
        self._pending.append((t_s, rel, kept))

    def _deliver(self, now_s: float) -> None:
        lat = self.cfg.target_latency_s
        while self._pending and self._pending[0][0] + lat <= now_s + 1e-9:
            t, rel, kept = self._pending.popleft()
            self._rel[kept] = rel[kept]
            self._t_frame[kept] = t

    def stale(self, now_s: float) -> NDArray[np.bool_]:
        """Vehicles whose newest delivered frame is older than ``stale_s``."""
        out: NDArray[np.bool_] = now_s - self._t_frame > self.stale_s
        return out

    def observe(self) -> Observations:
        obs = self.inner.observe()
        self._deliver(obs.t_s)
        return replace(obs, pad_rel_heading_m=self._rel.copy())

    def command(self, cmd: Arr) -> None:
        """The commands, with stale vehicles held (zero velocity) as the daemon holds."""
        now = self._t_req
        stale = self.stale(now)
        active = ~self.inner.done
        self.ticks += active
        self.stale_ticks += active & stale
        self.inner.command(np.where(stale[:, None], 0.0, cmd))

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s``, stopping at every frame's capture instant on the way."""
        end = self._t_req + dt_s
        period = 1.0 / self.cfg.target_hz
        t = self._t_req
        while self._k * period <= end + 1e-12:
            tc = self._k * period
            self.inner.step(max(0.0, tc - t))
            t = tc
            self._capture(tc)
            self._k += 1
        self.inner.step(max(0.0, end - t))
        self._t_req = end

    def outcomes(self) -> list[LandingOutcome | None]:
        return self.inner.outcomes()
