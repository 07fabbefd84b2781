"""Safety envelope: NaN → hold, per-axis limits, geofence, ceiling, landing-friendly floor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import HOLD, VehicleState, VelocityCommand
from aerolearn.daemon.envelope import (
    EnvelopeConfig,
    EnvelopeCounters,
    EnvelopeReport,
    apply_envelope,
)

CFG = EnvelopeConfig()
EPS = 1e-9


def vehicle(n: float = 0.0, e: float = 0.0, alt: float = 3.0, yaw: float = 0.0) -> VehicleState:
    return VehicleState(t_s=0.0, pos_ned_m=(n, e, -alt), vel_ned_mps=(0.0, 0.0, 0.0),
                        yaw_rad=yaw, altitude_m=alt)


def ned(cmd: VelocityCommand, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return cmd.forward_mps * c - cmd.right_mps * s, cmd.forward_mps * s + cmd.right_mps * c


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("axis", range(4))
def test_non_finite_command_becomes_hold(bad, axis):
    vals = [0.1, 0.2, 0.3, 0.4]
    vals[axis] = bad
    out, rep = apply_envelope(VelocityCommand.from_seq(vals), vehicle(), CFG)
    assert out == HOLD and rep.nan and rep.reasons == ("non-finite command",)


def test_a_command_inside_the_envelope_passes_unchanged():
    cmd = VelocityCommand(0.5, -0.3, 0.2, -0.4)
    out, rep = apply_envelope(cmd, vehicle(yaw=1.2), CFG)
    assert out == cmd and rep == EnvelopeReport(clamped=False, nan=False)


def test_each_axis_is_clamped_with_a_reason():
    out, rep = apply_envelope(VelocityCommand(3.0, 4.0, -5.0, 9.0), vehicle(), CFG)
    assert math.hypot(out.forward_mps, out.right_mps) == pytest.approx(CFG.max_horizontal_mps)
    assert out.forward_mps / out.right_mps == pytest.approx(0.75)  # direction kept
    assert out.down_mps == -CFG.max_up_mps and out.yaw_rate_rad_s == CFG.max_yaw_rate_rad_s
    assert rep.clamped and set(rep.reasons) == {"horizontal speed", "climb limit", "yaw rate"}


def test_descent_slows_near_the_ground_but_landing_stays_possible():
    down = VelocityCommand(0.0, 0.0, 5.0, 0.0)
    high, _ = apply_envelope(down, vehicle(alt=3.0), CFG)
    mid, _ = apply_envelope(down, vehicle(alt=0.5), CFG)
    ground, rep = apply_envelope(down, vehicle(alt=0.0), CFG)
    assert high.down_mps == CFG.max_down_mps
    assert mid.down_mps == pytest.approx(0.5 * (CFG.max_down_mps + CFG.landing_descent_mps))
    assert ground.down_mps == CFG.landing_descent_mps > 0.0 and "descent limit" in rep.reasons
    unknown, _ = apply_envelope(down, None, CFG)
    assert unknown.down_mps == CFG.landing_descent_mps


def test_ceiling_stops_the_climb_not_the_descent():
    up = VelocityCommand(0.0, 0.0, -1.0, 0.0)
    near = apply_envelope(up, vehicle(alt=CFG.ceiling_m - 0.25), CFG)[0]
    assert near.down_mps == pytest.approx(-0.5)
    assert apply_envelope(up, vehicle(alt=CFG.ceiling_m + 1.0), CFG)[0].down_mps == 0.0
    down = VelocityCommand(0.0, 0.0, 0.5, 0.0)
    assert apply_envelope(down, vehicle(alt=CFG.ceiling_m + 1.0), CFG)[0].down_mps == 0.5


def test_near_the_fence_only_velocity_back_inside_is_kept():
    half = CFG.geofence_half_m
    at_wall = vehicle(n=half, yaw=0.0)  # facing north, on the north wall
    out, rep = apply_envelope(VelocityCommand(1.0, 0.5, 0.0, 0.0), at_wall, CFG)
    assert out.forward_mps == pytest.approx(0.0, abs=EPS) and out.right_mps == 0.5
    assert rep.reasons == ("geofence",)
    back, rep = apply_envelope(VelocityCommand(-1.0, 0.0, 0.0, 0.0), at_wall, CFG)
    assert back.forward_mps == -1.0 and not rep.clamped
    halfway = vehicle(e=-(half - 0.5 * CFG.fence_margin_m), yaw=math.pi / 2)  # facing east
    out, _ = apply_envelope(VelocityCommand(-1.5, 0.0, 0.0, 0.0), halfway, CFG)  # flying west
    assert ned(out, math.pi / 2)[1] == pytest.approx(-0.5 * CFG.max_horizontal_mps)


def test_outside_the_fence_no_descent_unless_allowed():
    outside = vehicle(n=CFG.geofence_half_m + 2.0, alt=2.0)
    out, rep = apply_envelope(VelocityCommand(0.0, 0.0, 0.5, 0.0), outside, CFG)
    assert out.down_mps == 0.0 and "descent limit" in rep.reasons
    climb, _ = apply_envelope(VelocityCommand(0.0, 0.0, -0.5, 0.0), outside, CFG)
    assert climb.down_mps == -0.5
    lenient = EnvelopeConfig(descend_outside_fence=True)
    assert apply_envelope(VelocityCommand(0.0, 0.0, 0.5, 0.0), outside, lenient)[0].down_mps == 0.5


def test_vehicle_with_nan_fields_disables_only_what_needs_them():
    v = VehicleState(t_s=0.0, pos_ned_m=(math.nan, 0.0, 0.0), vel_ned_mps=(0.0, 0.0, 0.0),
                     yaw_rad=0.0, altitude_m=math.nan)
    out, _ = apply_envelope(VelocityCommand(1.0, 0.0, 1.0, 0.0), v, CFG)
    assert out.forward_mps == 1.0 and out.down_mps == CFG.landing_descent_mps


def test_random_commands_and_states_always_come_out_finite_and_inside():
    rng = np.random.default_rng(7)
    specials = np.array([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0])
    counters = EnvelopeCounters()
    half, margin = CFG.geofence_half_m, CFG.fence_margin_m
    for _ in range(5000):
        vals = rng.normal(0.0, 3.0, 4)
        if rng.random() < 0.1:
            vals[rng.integers(4)] = rng.choice(specials)
        n, e = rng.uniform(-1.5 * half, 1.5 * half, 2)
        yaw = rng.uniform(-4.0, 4.0)
        alt = rng.choice([rng.uniform(-0.5, 8.0), math.nan])
        veh = None if rng.random() < 0.1 else vehicle(n, e, alt, yaw)
        out, rep = apply_envelope(VelocityCommand.from_seq(vals), veh, CFG)
        counters = counters.add(rep)
        assert out.is_finite()
        assert math.hypot(out.forward_mps, out.right_mps) <= CFG.max_horizontal_mps + EPS
        assert -CFG.max_up_mps - EPS <= out.down_mps <= CFG.max_down_mps + EPS
        assert abs(out.yaw_rate_rad_s) <= CFG.max_yaw_rate_rad_s
        if veh is not None:  # outward NED velocity never exceeds the ramp to the wall
            vn, ve = ned(out, yaw)
            for v, off in ((vn, n), (ve, e)):
                assert v <= CFG.max_horizontal_mps * min(max((half - off) / margin, 0), 1) + EPS
                assert -v <= CFG.max_horizontal_mps * min(max((half + off) / margin, 0), 1) + EPS
    assert counters.ticks == 5000 and 0 < counters.nan < counters.clamped < counters.ticks


@pytest.mark.parametrize(
    "kwargs, key",
    [({"max_horizontal_mps": 0.0}, "max_horizontal_mps"),
     ({"fence_margin_m": 10.0}, "fence_margin_m"),
     ({"landing_descent_mps": 2.0}, "landing_descent_mps"),
     ({"home_north_m": math.nan}, "home_north_m")],
)
def test_config_errors_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        EnvelopeConfig(**kwargs)
