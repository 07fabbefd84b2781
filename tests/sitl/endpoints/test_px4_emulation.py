"""The PX4 emulation's flight logic in lockstep (no networking): the behaviours measured
on real PX4 SIH by tests/conformance, here fast and exact in vehicle time."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest

from aerolearn.core.types import StartPose
from sitl.endpoints.px4_emulation import (
    ACCEPTED,
    TEMPORARILY_REJECTED,
    FlightLogic,
    LogicConfig,
    Mode,
)
from sitl.sim import PadConfig, SimConfig, Simulator

DT = 0.01
NAN7 = (math.nan,) * 7


class Lockstep:
    """A FlightLogic and its simulator, stepped by hand; setpoints as MAVLink fields."""

    def __init__(self, start_alt_m: float = 2.5, **logic: Any) -> None:
        self.lg = FlightLogic(LogicConfig(**logic), Simulator(SimConfig()), seed=2,
                              start=StartPose(0.0, 0.0, start_alt_m, 0.0),
                              pad=PadConfig(motion="static"))
        self.t = 0.0

    def run(self, seconds: float, sp: tuple[float, float, float] | None = None) -> None:
        for _ in range(round(seconds / DT)):
            self.t += DT
            if sp is not None:
                self.lg.on_setpoint(SimpleNamespace(
                    coordinate_frame=8, type_mask=1479, x=0, y=0, z=0, vx=sp[0], vy=sp[1],
                    vz=sp[2], yaw=0, yaw_rate=0), self.t)
            self.lg.tick(self.t, DT)

    def cmd(self, command: int, *p: float) -> int:
        return self.lg.on_command(command, tuple(p) + NAN7[len(p):], self.t)

    def offboard(self) -> None:
        self.run(0.5, (0.0, 0.0, 0.0))
        assert self.cmd(176, 1, 6, 0) == ACCEPTED and self.lg.mode is Mode.OFFBOARD

    def forward_mps(self) -> float:
        return float(self.lg.sim.vehicle_state().vel_ned_mps[0])


@pytest.mark.parametrize(("response", "expected"), [
    ("px4_sih", (0.65, 0.75, 0.79)),  # PX4 SIH: 0.63-0.67 / 0.73-0.77 / 0.76-0.80
    ("direct", (0.95, 1.0, 1.0)),  # the simulator's own inner loop
])
def test_velocity_step_response(response: str, expected: tuple[float, ...]) -> None:
    v = Lockstep(velocity_response=response)
    v.offboard()
    v.run(1.5, (0.0, 0.0, 0.0))
    got = []
    for _ in range(3):
        v.run(1.0, (1.0, 0.0, 0.0))
        got.append(v.forward_mps())
    assert got == pytest.approx(expected, abs=0.07)


def test_last_setpoint_kept_until_com_of_loss_t_then_return_home_and_land() -> None:
    v = Lockstep()
    v.offboard()
    v.run(2.0, (1.0, 0.0, 0.0))
    before = v.forward_mps()
    v.run(0.9)  # the client stopped: PX4 flies the last setpoint until COM_OF_LOSS_T
    assert v.lg.mode is Mode.OFFBOARD and v.forward_mps() >= before - 0.05
    v.run(0.15)
    assert v.lg.mode is Mode.RTL and v.lg.failsafe  # COM_OBL_RC_ACT 0 -> NAV_RCL_ACT 2
    alt0 = -v.lg.sim.vehicle_state().pos_ned_m[2]
    v.run(3.0)
    assert -v.lg.sim.vehicle_state().pos_ned_m[2] > alt0 + 1.0  # climbs first
    v.run(40.0)
    assert v.lg.landed and not v.lg.armed
    out = v.lg.outcomes[-1]
    assert out is not None and out.landed and math.hypot(out.x_m, out.y_m) < 3.0
    # back on the ground: the user-intended mode returns; ARM refused there, fine after HOLD
    assert v.lg.mode is Mode.OFFBOARD and not v.lg.failsafe
    assert v.cmd(400, 1) == TEMPORARILY_REJECTED
    assert v.cmd(176, 1, 4, 3) == ACCEPTED and v.cmd(400, 1) == ACCEPTED


@pytest.mark.parametrize(("down_mps", "detected"), [(0.3, True), (0.2, False)])
def test_land_detector_needs_a_commanded_descent(down_mps: float, detected: bool) -> None:
    v = Lockstep(start_alt_m=0.6)
    v.offboard()
    v.run(8.0, (0.0, 0.0, down_mps))
    touch = [e for e in v.lg.events if e.kind == "touchdown"]
    assert touch, "never touched down"
    assert v.lg.landed is detected  # >= 1.1 x LNDMC_Z_VEL_MAX (0.25 m/s) or never
    if detected:
        landed = next(e for e in v.lg.events if e.kind == "landed")
        assert landed.t_s - touch[0].t_s == pytest.approx(v.lg.cfg.land_detect_s, abs=0.02)


def test_loss_action_land_and_acks_of_px4() -> None:
    v = Lockstep(offboard_loss_action=4)
    assert v.cmd(400, 0) == TEMPORARILY_REJECTED  # disarm in the air
    assert v.cmd(22) == ACCEPTED and v.lg.mode is Mode.TAKEOFF  # take-off in the air
    v.offboard()
    v.run(1.05)
    assert v.lg.mode is Mode.LAND
    assert v.lg.set_param("COM_OBL_RC_ACT", 3.0) and v.lg.param("COM_OBL_RC_ACT") == 3.0
    assert not v.lg.set_param("COM_OBL_RC_ACT", 6.0)  # Terminate: not emulated
