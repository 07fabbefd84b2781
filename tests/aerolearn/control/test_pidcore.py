"""The shared PID: derivative on measurement, dirty derivative, anti-windup, clamps."""

from __future__ import annotations

import math

import pytest

from aerolearn.control.pidcore import DirtyDerivative, Pid, PidGains
from aerolearn.core.config import from_mapping
from aerolearn.core.errors import ConfigError


def test_proportional_only_is_kp_times_error() -> None:
    pid = Pid(PidGains(2.0))
    assert pid.update(1.5, 0.5, 0.01) == pytest.approx(2.0)


def test_setpoint_step_gives_no_derivative_kick() -> None:
    pid = Pid(PidGains(1.0, 0.0, 5.0))
    pid.update(0.0, 0.3, 0.01)
    out = pid.update(1.0, 0.3, 0.01)  # setpoint jumps, measurement steady
    assert out == pytest.approx(1.0 * 0.7)


def test_measurement_step_does_give_derivative_action() -> None:
    pid = Pid(PidGains(0.0, 0.0, 1.0, tau_s=0.05))
    pid.update(0.0, 0.0, 0.01)
    out = pid.update(0.0, 0.1, 0.01)  # measurement rises: D opposes it
    assert out < -0.5


def test_dirty_derivative_tracks_a_ramp_and_starts_at_zero() -> None:
    d = DirtyDerivative(0.15)
    assert d.update(3.0, 0.01) == 0.0
    rate = 0.0
    for k in range(1, 300):
        rate = d.update(3.0 + 0.7 * k * 0.01, 0.01)
    assert rate == pytest.approx(0.7, abs=1e-3)


def test_dirty_derivative_band_limits_noise() -> None:
    d = DirtyDerivative(0.15)
    peak = 0.0
    for k in range(400):
        peak = max(peak, abs(d.update(1.0 if k % 2 else -1.0, 0.01)))
    # raw differencing would give 2/dt = 200; the filter's gain at Nyquist is 1/tau
    assert peak < 2.0 / 0.15 + 1.0


def test_measured_rate_replaces_the_filter() -> None:
    pid = Pid(PidGains(0.0, 0.0, 2.0))
    pid.update(0.0, 0.0, 0.01)
    assert pid.update(0.0, 5.0, 0.01, measurement_rate=0.25) == pytest.approx(-0.5)


def test_integrator_does_not_wind_up_while_saturated() -> None:
    pid = Pid(PidGains(1.0, 1.0, 0.0, out_limit=1.0))
    for _ in range(1000):  # 10 s of large error, output pinned at +1
        assert pid.update(5.0, 0.0, 0.01) == 1.0
    assert abs(pid.integral) < 0.05
    out = pid.update(-0.5, 0.0, 0.01)  # error reverses: output follows at once
    assert out < -0.4


def test_integral_contribution_is_clamped() -> None:
    pid = Pid(PidGains(0.0, 2.0, 0.0, i_limit=0.3))
    out = 0.0
    for _ in range(1000):
        out = pid.update(1.0, 0.0, 0.01)
    assert out == pytest.approx(0.3)


def test_out_range_overrides_symmetric_clamp() -> None:
    pid = Pid(PidGains(10.0, out_limit=1.0))
    assert pid.update(1.0, 0.0, 0.01, out_range=(-0.2, 0.4)) == 0.4
    assert pid.update(-1.0, 0.0, 0.01, out_range=(-0.2, 0.4)) == -0.2


def test_pi_loop_removes_steady_error_on_biased_first_order_plant() -> None:
    pid = Pid(PidGains(2.0, 1.0, 0.0))
    y, dt = 0.0, 0.01
    for _ in range(3000):
        u = pid.update(1.0, y, dt)
        y += dt * (u - y - 0.5)  # y' = u - y + bias
    assert y == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize(("key", "value"), [("kp", -1.0), ("ki", -0.1), ("tau_s", 0.0),
                                            ("out_limit", 0.0), ("kd", math.nan)])
def test_bad_gains_name_the_key(key: str, value: float) -> None:
    kwargs = {"kp": 1.0, key: value}
    with pytest.raises(ConfigError) as err:
        PidGains(**kwargs)
    assert err.value.key == key


def test_gains_load_from_a_table_with_the_dotted_key_on_error() -> None:
    g = from_mapping(PidGains, {"kp": 1, "ki": 0.5})
    assert (g.kp, g.ki, g.tau_s) == (1.0, 0.5, 0.15)
    with pytest.raises(ConfigError, match=r"\[reef.u.tau_s\]"):
        from_mapping(PidGains, {"kp": 1, "tau_s": -1}, prefix="reef.u")
