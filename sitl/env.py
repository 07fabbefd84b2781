"""Gymnasium environment of the landing task (registered as ``aerolearn/Landing-v0``).

Observation: the paper's four policy inputs, from the *sensed* streams the daemon sees
(``sim.target_state()``, ``sim.vehicle_state()``), never the truth:
``[pad_x_fwd_m, pad_y_right_m, yaw_rad (wrapped to [-π, π]), altitude_m]`` (float32).
Whenever a pad measurement is missing or invalid the last valid one is repeated (the
daemon's staleness handling is not the env's job); before the first one arrives, the pad's
true relative position at reset is used (the start pose is known).

Action: ``[forward_mps, right_mps, down_mps, yaw_rate_rad_s]``, bounded by the
:class:`~aerolearn.gamepads.mapping.StickShape` maxima (what a human could command).

Reward (shaped; uses the truth, which a reward may): ``-distance_weight × (3-D distance to
the pad centre) × dt`` per step; at the end ``+ landing_bonus × (1 − r / half pad size)`` for
a touchdown on the pad, ``− crash_penalty`` for a crash / floor landing / geofence exit.
``terminated`` on touchdown, crash or geofence; ``truncated`` on the simulator's timeout.
One seeded generator (``self.np_random``) draws the start (ring around the pad) and the
simulator's seed, so ``reset(seed=s)`` fixes the whole episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import LandingOutcome, StartPose, VelocityCommand
from aerolearn.gamepads.mapping import StickShape
from sitl.pilot.pilot import wrap_pi
from sitl.sim import PadConfig, SimConfig, Simulator
from sitl.world.starts import ring_starts

TERMINAL_REASONS_TRUNCATED = ("timeout",)


@dataclass(frozen=True, slots=True)
class EnvConfig:
    """Control rate, reward shaping, observation bounds and the random start ring."""

    control_hz: float = 50.0
    distance_weight: float = 1.0
    landing_bonus: float = 100.0
    crash_penalty: float = 100.0
    position_bound_m: float = 100.0
    altitude_bound_m: float = 100.0
    r_min_m: float = 1.5
    r_max_m: float = 3.0
    alt_min_m: float = 1.0
    alt_max_m: float = 2.5

    def __post_init__(self) -> None:
        check_positive("control_hz", self.control_hz)
        for name in ("distance_weight", "landing_bonus", "crash_penalty"):
            check_range(name, getattr(self, name), 0.0, None)
        check_positive("position_bound_m", self.position_bound_m)
        check_positive("altitude_bound_m", self.altitude_bound_m)
        check_range("r_min_m", self.r_min_m, 0.0, None)
        check_range("r_max_m", self.r_max_m, self.r_min_m, None)
        check_positive("alt_min_m", self.alt_min_m)
        check_range("alt_max_m", self.alt_max_m, self.alt_min_m, None)


class LandingEnv(gym.Env[np.ndarray, np.ndarray]):
    """Land the SITL quadrotor on its pad by body-velocity / yaw-rate setpoints."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, sim_config: SimConfig | None = None, env_config: EnvConfig | None = None,
                 shape: StickShape | None = None, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ConfigError("render_mode", f"got {render_mode!r}; allowed: None",
                              value=render_mode)
        self.render_mode = render_mode
        self.cfg = env_config or EnvConfig()
        self.shape = shape or StickShape()
        self.sim_config = sim_config or SimConfig()
        self.sim = Simulator(self.sim_config)
        self._pad = self.sim_config.pad
        self.metadata = {"render_modes": [], "render_fps": self.cfg.control_hz}
        s = self.shape
        high_a = np.array([s.max_horizontal_mps, s.max_horizontal_mps, s.max_vertical_mps,
                           s.max_yaw_rate_rad_s], dtype=np.float32)
        self.action_space: gym.spaces.Box = gym.spaces.Box(-high_a, high_a, dtype=np.float32)
        p, a = self.cfg.position_bound_m, self.cfg.altitude_bound_m
        self.observation_space: gym.spaces.Box = gym.spaces.Box(
            np.array([-p, -p, -math.pi, -a], dtype=np.float32),
            np.array([p, p, math.pi, a], dtype=np.float32), dtype=np.float32)
        self._pad_rel_m = (0.0, 0.0)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """New episode; ``options`` may carry ``"start"`` (StartPose) and ``"pad"`` (PadConfig)."""
        super().reset(seed=seed)
        options = options or {}
        start = options.get("start")
        pad = options.get("pad")
        if start is not None and not isinstance(start, StartPose):
            raise ConfigError("options.start", f"must be a StartPose, got {start!r}")
        if pad is not None and not isinstance(pad, PadConfig):
            raise ConfigError("options.pad", f"must be a PadConfig, got {pad!r}")
        c = self.cfg
        ring_seed, sim_seed = (int(v) for v in self.np_random.integers(0, 2**31 - 1, 2))
        if start is None:
            start = ring_starts(ring_seed, 1, c.r_min_m, c.r_max_m, c.alt_min_m, c.alt_max_m)[0]
        self._pad = pad or self.sim_config.pad
        truth = self.sim.reset(seed=sim_seed, start=start, pad=pad)
        self._pad_rel_m = (truth.pad_rel_heading_m[0], truth.pad_rel_heading_m[1])
        return self._observe(), {"start": start, "t_s": float(self.sim.t_s)}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the setpoint for one control period."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(4),
                    self.action_space.low, self.action_space.high)
        a = np.where(np.isfinite(a), a, 0.0)
        dt = 1.0 / self.cfg.control_hz
        self.sim.set_velocity_setpoint(VelocityCommand.from_seq(list(a)))
        self.sim.step(dt)
        obs = self._observe()
        outcome = self.sim.outcome if self.sim.done else None
        truncated = outcome is not None and outcome.reason in TERMINAL_REASONS_TRUNCATED
        terminated = self.sim.done and not truncated
        reward = -self.cfg.distance_weight * self._distance_m() * dt
        if terminated:
            reward += self._terminal_reward(outcome)
        info = {"outcome": outcome, "t_s": float(self.sim.t_s)}
        return obs, float(reward), bool(terminated), bool(truncated), info

    def _observe(self) -> np.ndarray:
        target = self.sim.target_state()
        if target is not None and target.valid:
            self._pad_rel_m = (target.pad_rel_heading_m[0], target.pad_rel_heading_m[1])
        veh = self.sim.vehicle_state()
        obs = np.array([self._pad_rel_m[0], self._pad_rel_m[1], wrap_pi(veh.yaw_rad),
                        veh.altitude_m], dtype=np.float32)
        obs = np.where(np.isfinite(obs), obs, 0.0).astype(np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _distance_m(self) -> float:
        t = self.sim.truth()
        return math.dist(t.pos_ned_m, t.pad_pos_ned_m)

    def _terminal_reward(self, outcome: LandingOutcome | None) -> float:
        if outcome is not None and outcome.landed and outcome.on_pad \
                and outcome.reason == "touchdown":
            half = self._pad.size_m / 2.0
            return self.cfg.landing_bonus * max(0.0, 1.0 - outcome.r_m / half)
        return -self.cfg.crash_penalty
