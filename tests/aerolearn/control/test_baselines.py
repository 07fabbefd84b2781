"""Classical landing baselines: design checks (pure) and landings in the real SITL."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerolearn.control import (
    BASELINES,
    ControlInput,
    LandingController,
    LandingLogicConfig,
    LandingPhase,
    descent_rate_mps,
)
from aerolearn.control.lqr import LqrAxisConfig, LqrLandingConfig, discrete_model, lqr_gain
from aerolearn.control.mrac import MracAxis, MracAxisConfig, MracLanding
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import (
    LandingOutcome,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from sitl.sim import PadConfig, SimConfig, Simulator
from sitl.world.starts import ring_starts

# ---- pure tests (no simulator) ------------------------------------------------------------

def test_registry_holds_the_three_baselines_and_each_acts() -> None:
    assert set(BASELINES) == {"pid", "lqr", "mrac"}
    obs = ControlInput((1.0, -0.5, 2.0), 0.3, 2.0, (0.0, 0.0, 0.0))
    for name, factory in BASELINES.items():
        ctrl = factory()
        ctrl.reset()
        cmd = ctrl.act(obs, 0.02)
        assert isinstance(cmd, VelocityCommand), name
        assert cmd.forward_mps > 0.0 and cmd.right_mps < 0.0, name  # towards the pad
        assert cmd.down_mps == pytest.approx(0.0, abs=0.05), name  # too far off to descend


@pytest.mark.parametrize("dt_s", [0.01, 0.02, 0.05])
def test_lqr_gain_is_stabilising(dt_s: float) -> None:
    for axis in (LqrAxisConfig(), LqrLandingConfig().vertical):
        a, b = discrete_model(axis.tau_v_s, dt_s)
        k = lqr_gain(axis, dt_s)
        eig = np.linalg.eigvals(a - b @ k)
        assert np.all(np.abs(eig) < 1.0)


def test_lqr_gain_matches_the_documented_design() -> None:
    k = lqr_gain(LqrAxisConfig(), 0.02)
    assert k[0] == pytest.approx([0.99, 0.45], abs=0.01)  # the module doc's numbers
    a, b = discrete_model(LqrAxisConfig().tau_v_s, 0.02)
    poles = np.log(np.linalg.eigvals(a - b @ k).astype(complex)) / 0.02
    assert np.all(poles.real < -0.5) and np.all(np.abs(poles.imag) < 1e-9)  # no overshoot


def _mismatched_run(cfg: MracAxisConfig, t_end_s: float = 300.0) -> tuple[np.ndarray, np.ndarray]:
    """MRAC on a plant with a slower, weaker, biased inner loop than its nominal model.

    Nominal: tau 0.3 s, gain 1, no bias. True: tau 0.6 s, gain 0.6, bias 0.1 m/s. The
    reference is a +-0.3 m square wave (period 30 s). Returns per-period RMS position
    tracking error and the parameter history.
    """
    ax, p, v, dt, half = MracAxis(cfg), 0.0, 0.0, 0.02, 15.0
    errs, params = [], []
    for k in range(int(t_end_s / dt)):
        r = 0.3 if (k * dt // half) % 2 == 0 else -0.3
        u = ax.step(r, p, v, dt)
        v += dt * (0.6 * u + 0.1 - v) / 0.6
        p += dt * v
        errs.append(ax.tracking_error[0])
        params.append(ax.params)
    per = int(2 * half / dt)
    e = np.array(errs).reshape(-1, per)
    return np.sqrt(np.mean(e**2, axis=1)), np.array(params)


def test_mrac_tracking_error_shrinks_on_a_mismatched_plant() -> None:
    rms, params = _mismatched_run(MracAxisConfig())
    assert rms[-1] < 0.4 * rms[0]
    assert np.all(np.diff(rms[:6]) < 0.0)  # steadily improving early on
    # and adaptation is what does it: the frozen nominal controller stays worse
    frozen = MracAxisConfig(gamma_x=(0.0, 0.0), gamma_r=0.0, gamma_b=0.0)
    rms_frozen, _ = _mismatched_run(frozen, 60.0)
    assert rms[-1] < 0.3 * rms_frozen[-1]


def test_mrac_parameters_stay_bounded() -> None:
    cfg = MracAxisConfig(gamma_x=(50.0, 50.0), gamma_r=50.0, gamma_b=50.0)  # aggressive
    _, params = _mismatched_run(cfg, 60.0)
    assert np.all(np.isfinite(params))
    (kp_lo, kp_hi), (kv_lo, kv_hi) = cfg.kx_bounds
    assert params[:, 0].min() >= kp_lo and params[:, 0].max() <= kp_hi
    assert params[:, 1].min() >= kv_lo and params[:, 1].max() <= kv_hi
    assert params[:, 2].min() >= cfg.kr_bounds[0] and params[:, 2].max() <= cfg.kr_bounds[1]
    assert np.abs(params[:, 3]).max() <= cfg.bias_bound_mps
    assert abs(params[-1, 3] - (-0.1 / 0.6)) < 0.1  # the bias estimate heads to the true one


def test_mrac_config_rejects_bounds_that_exclude_the_nominal_gain() -> None:
    with pytest.raises(ConfigError) as err:
        MracAxisConfig(kx_bounds=((-0.1, 0.0), (-1.0, 1.0)))
    assert err.value.key == "kx_bounds[0]"


def test_descent_logic_phases() -> None:
    cfg = LandingLogicConfig()
    assert descent_rate_mps(cfg, 2.0, 1.0) == (0.0, LandingPhase.ALIGN)
    rate, phase = descent_rate_mps(cfg, 2.0, 0.05)
    assert phase == LandingPhase.DESCEND and rate == pytest.approx(cfg.descent_rate_mps)
    mid, _ = descent_rate_mps(cfg, 2.0, 0.5 * (cfg.descend_radius_m + cfg.hold_radius_m))
    assert 0.0 < mid < cfg.descent_rate_mps
    slow, _ = descent_rate_mps(cfg, 0.5 * (cfg.slow_altitude_m + cfg.final_altitude_m), 0.0)
    assert cfg.final_rate_mps < slow < cfg.descent_rate_mps
    assert descent_rate_mps(cfg, 0.2, 0.2) == (cfg.final_rate_mps, LandingPhase.FINAL)
    assert descent_rate_mps(cfg, 0.2, 0.5) == (0.0, LandingPhase.ALIGN)


def test_landing_logic_config_names_the_bad_key() -> None:
    with pytest.raises(ConfigError) as err:
        LandingLogicConfig(hold_radius_m=0.1)
    assert err.value.key == "hold_radius_m"


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_lost_or_nan_target_holds_position(name: str) -> None:
    ctrl = BASELINES[name]()
    ctrl.act(ControlInput((1.0, 1.0, 2.0), 0.0, 2.0), 0.02)
    for obs in (ControlInput((1.0, 1.0, 2.0), 0.0, 2.0, pad_valid=False),
                ControlInput((math.nan, 1.0, 2.0), 0.0, 2.0)):
        cmd = ctrl.act(obs, 0.02)
        assert (cmd.forward_mps, cmd.right_mps, cmd.down_mps) == (0.0, 0.0, 0.0)
        assert ctrl.phase == LandingPhase.NO_TARGET  # type: ignore[attr-defined]


def test_heading_is_held_across_the_wrap() -> None:
    ctrl = BASELINES["pid"]()
    ctrl.act(ControlInput((0.0, 0.0, 2.0), math.pi - 0.05, 2.0), 0.02)
    cmd = ctrl.act(ControlInput((0.0, 0.0, 2.0), -math.pi + 0.05, 2.0), 0.02)  # yawed +0.1
    assert cmd.yaw_rate_rad_s == pytest.approx(-0.8 * 0.1, abs=1e-6)


def test_control_input_rotates_velocity_into_the_heading_frame() -> None:
    veh = VehicleState(0.0, (0.0, 0.0, -2.0), (1.0, 0.0, 0.2), math.pi / 2, 2.0)
    obs = ControlInput.from_states(veh, TargetState(0.0, (0.5, 0.1, 2.0)))
    assert obs.vel_heading_mps == pytest.approx((0.0, -1.0, 0.2), abs=1e-12)  # north = left
    assert obs.pad_valid and obs.pad_rel_heading_m == (0.5, 0.1, 2.0)
    assert not ControlInput.from_states(veh, None).pad_valid


# ---- landings in the real SITL --------------------------------------------------------------

STARTS = ring_starts(seed=11, n=3)  # radius 1.5-3 m, altitude 1-2.5 m, any heading


def fly(ctrl: LandingController, start: StartPose, seed: int, *, dt_s: float = 0.02,
        with_velocity: bool = True) -> LandingOutcome:
    """One lockstep episode: the controller sees only the sensed states, as the daemon does."""
    sim = Simulator(SimConfig())
    sim.reset(seed=seed, start=start, pad=PadConfig(motion="static"))
    ctrl.reset()
    while not sim.done:
        obs = ControlInput.from_states(sim.vehicle_state(), sim.target_state())
        if not with_velocity:
            obs = dataclasses.replace(obs, vel_heading_mps=None)
        sim.set_velocity_setpoint(ctrl.act(obs, dt_s))
        sim.step(dt_s)
    assert sim.outcome is not None
    return sim.outcome


def test_starts_cover_the_ring() -> None:
    radii = [math.hypot(s.north_m, s.east_m) for s in STARTS]
    assert all(1.5 <= r <= 3.0 for r in radii) and all(1.0 <= s.altitude_m <= 2.5 for s in STARTS)


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_lands_on_the_static_pad(name: str) -> None:
    for i, start in enumerate(STARTS):
        out = fly(BASELINES[name](), start, seed=100 + i)
        assert out.reason == "touchdown" and out.landed and out.on_pad, (name, i, out)
        assert out.r_m < 0.3, (name, i, out)
        assert out.touchdown_speed_mps < 0.3, (name, i, out)  # the slow final descent


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_lands_without_a_velocity_estimate(name: str) -> None:
    out = fly(BASELINES[name](), STARTS[0], seed=7, with_velocity=False)
    assert out.reason == "touchdown" and out.on_pad and out.r_m < 0.3, (name, out)


def test_mrac_parameters_stay_bounded_in_the_sitl() -> None:
    ctrl = MracLanding()
    out = fly(ctrl, STARTS[1], seed=3)
    assert out.on_pad
    for axis in ctrl.axes:
        kp, kv, kr, bias = axis.params
        (kp_lo, kp_hi), (kv_lo, kv_hi) = axis.cfg.kx_bounds
        assert all(math.isfinite(p) for p in axis.params)
        assert kp_lo <= kp <= kp_hi and kv_lo <= kv <= kv_hi
        assert abs(bias) <= axis.cfg.bias_bound_mps
        assert axis.cfg.kr_bounds[0] <= kr <= axis.cfg.kr_bounds[1]
