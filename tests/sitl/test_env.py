"""The Gymnasium landing environment: API conformance, determinism, episode ends."""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sitl
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose
from sitl.env import EnvConfig, LandingEnv
from sitl.sim import PadConfig, SimConfig


def test_registered_env_passes_the_gymnasium_checker() -> None:
    env = gymnasium.make(sitl.LANDING_ENV_ID)
    try:
        assert isinstance(env.unwrapped, LandingEnv)
        check_env(env.unwrapped)  # warnings are errors in this suite
    finally:
        env.close()


def test_spaces_follow_the_paper_inputs_and_stick_limits() -> None:
    env = LandingEnv()
    assert env.observation_space.shape == (4,) and env.action_space.shape == (4,)
    s = env.shape
    assert env.action_space.high.tolist() == pytest.approx(
        [s.max_horizontal_mps, s.max_horizontal_mps, s.max_vertical_mps, s.max_yaw_rate_rad_s])
    start = StartPose(north_m=-2.0, east_m=0.0, altitude_m=1.5, yaw_rad=0.0)
    obs, info = env.reset(seed=0, options={"start": start})
    assert info["start"] == start
    assert obs[0] == pytest.approx(2.0, abs=0.1)  # pad 2 m ahead (facing north)
    assert obs[1] == pytest.approx(0.0, abs=0.1)
    assert obs[2] == pytest.approx(0.0, abs=0.05)
    assert obs[3] == pytest.approx(1.5, abs=0.15)


def test_yaw_observation_is_wrapped() -> None:
    env = LandingEnv()
    start = StartPose(north_m=-2.0, east_m=0.0, altitude_m=1.5, yaw_rad=3.1)
    env.reset(seed=0, options={"start": start})
    yaws = []
    for _ in range(100):  # turn clockwise through +π
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.8], dtype=np.float32))
        yaws.append(float(obs[2]))
    assert all(-math.pi <= y <= math.pi for y in yaws)
    assert min(yaws) < -2.0  # went through the wrap


def rollout(seed: int, n: int = 40) -> list[tuple[np.ndarray, float]]:
    env = LandingEnv()
    env.reset(seed=seed)
    env.action_space.seed(seed)
    out = []
    for _ in range(n):
        obs, reward, *_ = env.step(env.action_space.sample())
        out.append((obs, reward))
    return out


def test_same_seed_same_episode() -> None:
    a, b, c = rollout(3), rollout(3), rollout(4)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0][0], c[0][0])


def fly_down(env: LandingEnv, gain: float = 0.8,
             max_steps: int = 3000) -> tuple[bool, bool, dict[str, Any], float, float]:
    """A crude P controller on the observation; returns the last step's result."""
    obs, _ = env.reset(seed=5, options={"start": StartPose(-1.0, 0.5, 1.2, 0.0)})
    total = 0.0
    for _ in range(max_steps):
        fwd, right = np.clip(gain * obs[:2], -0.5, 0.5)
        down = 0.25 if math.hypot(obs[0], obs[1]) < 0.15 else 0.0
        obs, reward, terminated, truncated, info = env.step(
            np.array([fwd, right, down, 0.0], dtype=np.float32))
        total += reward
        if terminated or truncated:
            return terminated, truncated, info, reward, total
    raise AssertionError("episode did not end")


def test_landing_on_the_pad_terminates_with_a_bonus() -> None:
    terminated, truncated, info, last, _ = fly_down(LandingEnv())
    assert terminated and not truncated
    assert info["outcome"].on_pad and info["outcome"].reason == "touchdown"
    assert last > 0.0  # the bonus outweighs the per-step distance cost


def test_timeout_truncates() -> None:
    env = LandingEnv(sim_config=SimConfig(max_episode_s=1.0))
    env.reset(seed=0, options={"start": StartPose(-2.0, 0.0, 1.5, 0.0)})
    zero = np.zeros(4, dtype=np.float32)
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(zero)
        if terminated or truncated:
            break
    assert truncated and not terminated and info["outcome"].reason == "timeout"
    assert reward < 0.0


def test_reset_options_are_checked_and_a_moving_pad_moves() -> None:
    env = LandingEnv()
    with pytest.raises(ConfigError, match="options.start"):
        env.reset(seed=0, options={"start": (1.0, 2.0)})
    start = StartPose(0.0, -2.0, 1.5, 0.0)
    env.reset(seed=0, options={"start": start, "pad": PadConfig(motion="line")})
    x0 = env.sim.truth().pad_pos_ned_m[0]
    for _ in range(50):
        env.step(np.zeros(4, dtype=np.float32))
    assert env.sim.truth().pad_pos_ned_m[0] - x0 == pytest.approx(0.25, abs=0.05)


def test_env_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="control_hz"):
        EnvConfig(control_hz=0.0)
