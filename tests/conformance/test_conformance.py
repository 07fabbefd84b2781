"""The emulation and real PX4 SIH answer the same probes alike (each test runs on both).

Expected values are PX4's: its documented defaults and what PX4 SIH (main, 2026-03) was
measured to do (../shared/px4-sitl/README.md, and this suite's own runs). Mode changes are
seen in 1 Hz heartbeats, so mode timing allows one heartbeat period.
"""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import common as m

pytestmark = pytest.mark.slow

OFFBOARD, HOLD, LAND, RTL = 0x00060000, 0x03040000, 0x06040000, 0x05040000
ACCEPTED, TEMP_REJECTED = m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_TEMPORARILY_REJECTED
HB_PERIOD_S = 1.05
PX4_DEFAULTS = {"MIS_TAKEOFF_ALT": 2.5, "MPC_TKO_SPEED": 1.5, "MPC_LAND_SPEED": 0.7,
                "COM_OBL_RC_ACT": 0, "COM_OF_LOSS_T": 1.0, "NAV_RCL_ACT": 2,
                "COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0, "COM_OBC_LOSS_T": 5.0,
                "RTL_RETURN_ALT": 30.0, "LNDMC_Z_VEL_MAX": 0.25}
# PX4 SIH's onboard-port rates (Hz) of the messages both targets must stream
PX4_STREAMS_HZ = {"HEARTBEAT": 1, "SYS_STATUS": 5, "EXTENDED_SYS_STATE": 5,
                  "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "HIGHRES_IMU": 50,
                  "GLOBAL_POSITION_INT": 50, "LOCAL_POSITION_NED": 30, "DISTANCE_SENSOR": 10,
                  "GPS_RAW_INT": 8, "HOME_POSITION": 0.5}
LINK_CAPABILITIES = (m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                     | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                     | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                     | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
PX4_CAPABILITIES = 59647  # what PX4 SIH main claims


def ran(out: dict[str, Any], *keys: str) -> None:
    assert "error" not in out, out.get("error")
    missing = [k for k in keys if k not in out]
    assert not missing, f"not measured: {missing}"


def test_default_parameters(measured: dict[str, Any]) -> None:
    ran(measured, *(f"param.{n}" for n in PX4_DEFAULTS))
    got = {n: measured[f"param.{n}"] for n in PX4_DEFAULTS}
    assert got == pytest.approx(PX4_DEFAULTS, abs=1e-6)


def test_heartbeat_modes_and_base_mode_flags(measured: dict[str, Any]) -> None:
    ran(measured, "ground_custom_mode", "air_hold_base_mode", "offboard_custom_mode")
    assert measured["ground_custom_mode"] == HOLD
    flags = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
             | m.MAV_MODE_FLAG_GUIDED_ENABLED | m.MAV_MODE_FLAG_AUTO_ENABLED)
    assert measured["ground_base_mode"] == flags  # disarmed HOLD: 29
    assert measured["air_hold_base_mode"] == flags | m.MAV_MODE_FLAG_SAFETY_ARMED
    assert measured["offboard_custom_mode"] == OFFBOARD
    assert measured["offboard_base_mode"] & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert measured["ground_system_status"] == m.MAV_STATE_STANDBY
    assert measured["ground_landed_state"] == m.MAV_LANDED_STATE_ON_GROUND
    assert measured["air_landed_state"] == m.MAV_LANDED_STATE_IN_AIR


def test_command_acks(measured: dict[str, Any]) -> None:
    ran(measured, "ack.offboard_no_setpoints_ground", "ack.disarm_in_air")
    # offboard with no setpoints on the ground: accepted (PX4 may or may not switch)
    assert measured["ack.offboard_no_setpoints_ground"] == [ACCEPTED, ACCEPTED]
    assert measured["mode_after_offboard_ground"] in (HOLD, OFFBOARD)  # PX4 varies
    assert measured["ack.takeoff_disarmed"] == [ACCEPTED]
    assert measured["ack.takeoff"] == [ACCEPTED]
    assert measured["ack.takeoff_in_air"] == [ACCEPTED]
    assert measured["ack.disarm_in_air"] == [TEMP_REJECTED]
    for key in ("ack.hold_ground", "ack.offboard", "ack.offboard_from_rtl",
                "ack.hold_after_land"):  # two acks per accepted mode change
        assert measured[key] == [ACCEPTED, ACCEPTED], key


def test_setpoint_frames(measured: dict[str, Any]) -> None:
    ran(measured, "frame1_east_mps", "loss_after_s")
    assert measured["frame1_mode"] == OFFBOARD
    assert measured["frame1_east_mps"] == pytest.approx(0.6, abs=0.25)  # frame 1 flown
    step = measured["velocity_step_mps"]  # frame 8, PX4 SIH: 0.63-0.67/0.73-0.77/0.76-0.80
    assert step == pytest.approx([0.65, 0.75, 0.79], abs=0.15)
    # frame 12 only: rejected, so offboard is lost COM_OF_LOSS_T after the last frame 8; the
    # mode is seen in a 1 Hz HEARTBEAT, which a loaded machine may deliver one period late
    assert 0.9 <= measured["loss_after_s"] <= 1.0 + 2 * HB_PERIOD_S + 0.3


def test_last_setpoint_kept_then_default_loss_action_is_return(measured: dict[str, Any]
                                                                 ) -> None:
    ran(measured, "kept_setpoint_mps", "loss_mode", "rtl_alt_after_4s_m")
    before, after_0p8s = measured["kept_setpoint_mps"]
    assert after_0p8s >= before - 0.1 and after_0p8s > 0.6  # still flying the 1 m/s
    assert measured["loss_mode"] == RTL  # COM_OBL_RC_ACT 0 -> NAV_RCL_ACT 2
    assert measured["rtl_mode_after_4s"] == RTL
    # Return: no descent yet (PX4's return altitude follows RTL_CONE_ANG near home, so how
    # far it climbs varies: -0.5 .. +1.7 m measured), and not away from home
    assert measured["rtl_alt_after_4s_m"] > 1.5
    assert measured["rtl_home_closer_m"] > -0.5


def test_loss_action_land_detection_and_disarm(measured: dict[str, Any]) -> None:
    ran(measured, "land_loss_mode", "land_detected", "disarm_after_land_s")
    assert measured["set.COM_OBL_RC_ACT"] == 4
    assert measured["land_loss_mode"] == LAND
    assert 0.9 <= measured["land_loss_after_s"] <= 1.0 + HB_PERIOD_S + 0.1
    assert measured["land_descent_mps"] == pytest.approx(0.7, abs=0.2)  # MPC_LAND_SPEED
    assert measured["land_crawl_mps"] == pytest.approx(0.3, abs=0.16)  # MPC_LAND_CRWL
    assert measured["land_detected"]
    assert 0.5 <= measured["land_detect_after_touch_s"] <= 5.0
    assert measured["disarmed"]
    assert 1.9 <= measured["disarm_after_land_s"] <= 2.0 + HB_PERIOD_S  # COM_DISARM_LAND


def test_rearm_after_land_needs_hold(measured: dict[str, Any]) -> None:
    ran(measured, "mode_after_disarm", "ack.arm_after_hold")
    assert measured["mode_after_disarm"] == OFFBOARD  # the user-intended mode returns
    assert measured["ack.arm_after_land"] == [TEMP_REJECTED]
    assert measured["ack.arm_after_hold"] == [ACCEPTED]
    assert measured["ack.disarm_on_ground"] == [ACCEPTED]


def test_takeoff(measured: dict[str, Any]) -> None:
    ran(measured, "takeoff_alt_m", "takeoff_climb_mps")
    assert measured["takeoff_done"]
    # MIS_TAKEOFF_ALT 2.5, as PX4's own estimate reads it: its ground level moves by up to
    # ~0.5 m between starts (1.68 m seen in CI), so the band is wide but excludes the old 1.5
    assert measured["takeoff_alt_m"] == pytest.approx(2.4, abs=0.8)
    assert 0.35 <= measured["takeoff_climb_mps"] <= 1.4  # 0.8 -> 1.6 m; PX4 SIH: 0.5-0.76


def test_stream_set_and_rates(measured: dict[str, Any]) -> None:
    ran(measured, "stream_rates_hz")
    rates = measured["stream_rates_hz"]
    got = {k: rates.get(k, 0.0) for k in PX4_STREAMS_HZ}
    assert got == pytest.approx(PX4_STREAMS_HZ, rel=0.15, abs=0.3)
    assert "LANDING_TARGET" not in rates  # PX4 sends none; a camera component does


def test_autopilot_version(measured: dict[str, Any]) -> None:
    ran(measured, "autopilot_version")
    av = measured["autopilot_version"]
    assert av is not None
    assert av["capabilities"] & LINK_CAPABILITIES == LINK_CAPABILITIES
    assert av["capabilities"] & ~PX4_CAPABILITIES == 0  # claims nothing PX4 does not
    assert av["flight_sw_version"] >> 16 == 0x0111  # 1.17


FIGURES = ("loss_after_s", "land_loss_after_s", "land_descent_mps", "land_crawl_mps",
           "land_detect_after_touch_s", "disarm_after_land_s", "takeoff_climb_mps",
           "takeoff_alt_m", "frame1_east_mps", "rtl_climb_m")


def test_figures_reported(request: pytest.FixtureRequest, measured: dict[str, Any],
                          report: Any) -> None:
    """The measured figures, per target, in the terminal summary (for the README table)."""
    ran(measured, *FIGURES, "velocity_step_mps")
    target = request.node.callspec.params["measured"]
    for key in FIGURES:
        report(f"conformance {target}: {key}", float(measured[key]))
    for i, v in enumerate(measured["velocity_step_mps"], 1):
        report(f"conformance {target}: velocity step after {i} s", float(v))
