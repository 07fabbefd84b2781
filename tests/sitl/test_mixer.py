"""Mixer desaturation (PX4-style, airmode off): roll/pitch before collective thrust, yaw
last, every rotor within its range; and the full-throttle attitude step it makes possible."""

from __future__ import annotations

import math

import pytest

from aerolearn.core.types import StartPose
from sitl.inner_loop import InnerLoopConfig, make_gains, mixer
from sitl.physics.dynamics import make_plant
from sitl.physics.params import load_vehicle, resolve_path
from sitl.physics.plant import ARRAY, SCALAR
from sitl.sim import SimConfig, Simulator, WindConfig

VP = load_vehicle(resolve_path("configs/vehicle.toml"))
G = make_gains(InnerLoopConfig(), VP)
PL = make_plant(VP, 0.002)
CALM = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)


def realised(w: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Thrust and moments the rotor speeds produce (rotor geometry, no ground effect)."""
    t = [PL.k_thrust * wi * wi for wi in w]
    return (sum(t), sum(-y * ti for (_, y, *_), ti in zip(PL.rotor_table, t, strict=True)),
            sum(x * ti for (x, *_), ti in zip(PL.rotor_table, t, strict=True)),
            sum(row[3] * wi * wi for row, wi in zip(PL.rotor_table, w, strict=True)))


def in_range(w: tuple[float, ...]) -> bool:
    lo, hi = math.sqrt(G.omega2_min), math.sqrt(G.omega2_max)
    return all(lo - 1e-9 <= wi <= hi + 1e-9 for wi in w)


def test_unsaturated_demand_is_allocated_exactly() -> None:
    demand = (VP.mass_kg * 9.80665, 0.05, -0.03, 0.004)
    got = realised(mixer(SCALAR, G, *demand))
    assert got == pytest.approx(demand, rel=1e-9, abs=1e-12)


def test_full_throttle_keeps_roll_pitch_by_giving_up_thrust() -> None:
    demand = (G.thrust_max_n, 0.3, 0.2, 0.0)
    w = mixer(SCALAR, G, *demand)
    thrust, mx, my, _ = realised(w)
    assert in_range(w) and max(w) == pytest.approx(VP.omega_max_rad_s)
    assert (mx, my) == pytest.approx(demand[1:3], rel=1e-9)  # full roll/pitch authority
    assert 0.7 * G.thrust_max_n < thrust < G.thrust_max_n  # the collective gave way


def test_yaw_is_the_lowest_priority_and_gets_some_room_at_full_throttle() -> None:
    no_yaw = realised(mixer(SCALAR, G, G.thrust_max_n, 0.3, 0.2, 0.0))[0]
    for yaw in (0.05, -0.05):  # fits once the collective gives up at most 15 %
        thrust, mx, my, mz = realised(mixer(SCALAR, G, G.thrust_max_n, 0.3, 0.2, yaw))
        assert mz == pytest.approx(yaw, rel=1e-9) and (mx, my) == pytest.approx((0.3, 0.2))
        assert 0.85 * no_yaw <= thrust < no_yaw
    demand = (G.thrust_max_n, 0.3, 0.2, 0.3)
    w = mixer(SCALAR, G, *demand)
    thrust, mx, my, mz = realised(w)
    assert in_range(w) and thrust == pytest.approx(0.85 * no_yaw, rel=0.02)
    assert (mx, my) == pytest.approx(demand[1:3], rel=1e-9)
    assert 0.0 < mz < demand[3]  # scaled down, same sign, not dropped


def test_impossible_roll_pitch_is_scaled_keeping_its_direction() -> None:
    w = mixer(SCALAR, G, VP.mass_kg * 9.80665, 3.0, 1.5, 0.0)
    _, mx, my, _ = realised(w)
    assert in_range(w) and mx / my == pytest.approx(2.0, rel=1e-9) and 0.0 < mx < 3.0


def test_low_collective_is_never_raised_to_make_room() -> None:
    thrust = 4.0 * PL.k_thrust * G.omega2_min * 1.5  # just above idle
    w = mixer(SCALAR, G, thrust, 0.2, 0.0, 0.0)
    got, mx, _, _ = realised(w)
    assert in_range(w) and got == pytest.approx(thrust, rel=1e-9) and 0.0 < mx < 0.2


def test_array_mixer_equals_scalar_mixer() -> None:
    import numpy as np

    cases = [(9.8, 0.05, -0.03, 0.004), (G.thrust_max_n, 0.3, 0.2, 0.05),
             (9.8, 3.0, 1.5, -0.2), (1.2, 0.2, 0.0, 0.01)]
    arr = mixer(ARRAY, G, *(np.array(c) for c in zip(*cases, strict=True)))
    for i, c in enumerate(cases):
        assert [float(a[i]) for a in arr] == pytest.approx(mixer(SCALAR, G, *c), rel=1e-12)


def pitch_of(sim: Simulator) -> float:
    qw, qx, qy, qz = sim.truth().quat_wxyz
    return math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))


def test_full_throttle_attitude_step_has_bounded_overshoot_and_no_dip() -> None:
    # before desaturation: 0.749 rad peak (25 %), then a dip to 0.479 rad (-20 %)
    sim = Simulator(SimConfig(wind=CALM, geofence_half_m=100.0, ceiling_m=100.0))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 3.0))
    sim.set_attitude_setpoint(0.0, 0.6, 0.0, 1.0)
    trace = []
    for _ in range(400):
        sim.step(0.005)
        trace.append((sim.t_s, pitch_of(sim)))
    assert not sim.done
    reached = next(t for t, p in trace if p >= 0.57)
    assert reached < 0.35
    assert max(p for _, p in trace) < 0.66  # < 10 % overshoot
    # no dip: within 10 % from then on, while the airspeed grows past 15 m/s (rotor drag)
    assert min(p for t, p in trace if t >= reached) > 0.54
    assert math.hypot(*sim.truth().vel_ned_mps[:2]) > 15.0
