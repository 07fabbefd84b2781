"""The batched SITL runs the scalar SITL's equations: same inputs, same trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerolearn.core.types import StartPose, VelocityCommand
from sitl.batched import BatchedSim, clamp_velocity_array
from sitl.inner_loop import InnerLoopConfig, clamp_velocity
from sitl.sim import PadConfig, SimConfig, Simulator, WindConfig

CALM = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)
STARTS = [StartPose(-2.0, 1.0, 2.0, 0.3), StartPose(0.3, 0.2, 0.6, -1.0),
          StartPose(0.45, -0.2, 0.5, 2.5), StartPose(3.0, -3.0, 1.2, -2.9)]
CMDS = [(0.5, 0.2, 0.3, 0.2), (0.1, -0.3, 0.4, -0.5), (0.0, 0.0, 0.6, 0.0), (1.5, 0.0, -0.2, 1.0)]


def scalar_sims(cfg: SimConfig, pad: PadConfig | None = None) -> list[Simulator]:
    sims = []
    for st in STARTS:
        sim = Simulator(cfg)
        sim.reset(seed=1, start=st, pad=pad)
        sims.append(sim)
    return sims


@pytest.mark.parametrize("pad", [None, PadConfig(motion="line", speed_mps=0.3, heading_rad=1.0)])
def test_batched_matches_scalar_in_velocity_mode(pad: PadConfig | None) -> None:
    cfg = SimConfig(wind=CALM)
    batch = BatchedSim(cfg, n=len(STARTS))
    batch.reset(seed=1, starts=STARTS, pad=pad)
    sims = scalar_sims(cfg, pad)
    for i in range(150):
        cmds = CMDS if i < 75 else [(-f, r, d, -y) for f, r, d, y in CMDS]
        batch.set_velocity_setpoints(np.array(cmds))
        for sim, c in zip(sims, cmds, strict=True):
            sim.set_velocity_setpoint(VelocityCommand(*c))
            sim.step(0.02)
        batch.step(0.02)
        scalar = np.array([sim._s for sim in sims])
        np.testing.assert_allclose(batch.state, scalar, rtol=0, atol=1e-9)
    outcomes = batch.outcomes()
    assert [o.reason if o else None for o in outcomes] == \
        [s.outcome.reason if s.outcome else None for s in sims]
    assert any(o is not None and o.on_pad for o in outcomes)  # the pad landings happened
    for o, sim in zip(outcomes, sims, strict=True):
        if o is not None:
            assert sim.outcome is not None
            assert o.x_m == pytest.approx(sim.outcome.x_m, abs=1e-9)
            assert o.touchdown_speed_mps == pytest.approx(sim.outcome.touchdown_speed_mps)
    rel = np.array([sim.truth().pad_rel_heading_m for sim in sims])
    np.testing.assert_allclose(batch.pad_rel_heading_m(), rel, atol=1e-9)


def test_batched_matches_scalar_in_attitude_mode_with_payload() -> None:
    cfg = SimConfig(wind=CALM)
    batch = BatchedSim(cfg, n=len(STARTS))
    batch.reset(seed=1, starts=STARTS)
    sims = scalar_sims(cfg)
    cmds = [(0.05, -0.02, 0.3, 0.36), (0.0, 0.1, -0.2, 0.38), (-0.1, 0.0, 0.0, 0.37),
            (0.02, 0.02, 0.5, 0.4)]
    batch.set_payload(0.1, (0.01, 0.0, 0.005))
    for sim in sims:
        sim.set_payload(0.1, (0.01, 0.0, 0.005))
    for _ in range(50):
        batch.set_attitude_setpoints(np.array(cmds))
        for sim, c in zip(sims, cmds, strict=True):
            sim.set_attitude_setpoint(*c)
            sim.step(0.02)
        batch.step(0.02)
    np.testing.assert_allclose(batch.state, np.array([s._s for s in sims]), rtol=0, atol=1e-9)


def test_batched_clamp_equals_scalar_clamp() -> None:
    cfg = InnerLoopConfig()
    cmds = np.array([[3.0, 4.0, 5.0, -5.0], [0.1, -0.2, -3.0, 0.3], [np.nan, 1.0, np.inf, 0.0]])
    got = np.stack(clamp_velocity_array(cfg, cmds), axis=1)
    want = np.array([clamp_velocity(cfg, *row) for row in cmds.tolist()])
    np.testing.assert_allclose(got, want, atol=1e-15)


def test_thousand_vehicles_step_together_with_every_effect() -> None:
    rng = np.random.default_rng(0)
    starts = [StartPose(float(n), float(e), 1.5) for n, e in rng.uniform(-3, 3, (1000, 2))]
    batch = BatchedSim(SimConfig(), n=1000)
    batch.reset(seed=5, starts=starts)
    batch.set_velocity_setpoints(np.tile([0.0, 0.0, 0.6, 0.0], (1000, 1)))
    batch.step(3.0)
    assert batch.state.shape == (1000, 17) and np.isfinite(batch.state).all()
    out = batch.outcomes()
    landed = [o for o in out if o is not None]
    assert len(landed) == 1000 and all(o.reason == "touchdown" for o in landed)
    on_pad = sum(o.on_pad for o in landed)
    expected = sum(abs(s.north_m) <= 0.5 and abs(s.east_m) <= 0.5 for s in starts)
    assert abs(on_pad - expected) <= 10  # wind drift may move a few across the edge
    # gusts are seeded per vehicle: trajectories differ though the commands are the same
    drift = [o.x_m - s.north_m for o, s in zip(landed, starts, strict=True)]
    assert 1e-3 < float(np.ptp(drift)) < 0.5 and not math.isnan(landed[0].r_m)
