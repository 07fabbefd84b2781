"""MAVSDK telemetry conversions with plain objects shaped like MAVSDK 4's items."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace as NS

import pytest

from aerolearn.core.clock import LockstepClock
from aerolearn.links.mavlink_target import MAV_FRAME_LOCAL_NED
from aerolearn.links.mavsdk_telemetry import GRAVITY_MPS2, MavsdkTelemetry


def _position(n: float, e: float, d: float) -> NS:
    return NS(position=NS(north_m=n, east_m=e, down_m=d),
              velocity=NS(north_m_s=0.1, east_m_s=0.0, down_m_s=0.2))


def _imu(forward: float, right: float, down: float) -> NS:
    return NS(acceleration_frd=NS(forward_m_s2=forward, right_m_s2=right, down_m_s2=down))


def test_no_vehicle_before_a_position_then_position_and_flags() -> None:
    clock = LockstepClock(5.0)
    tel = MavsdkTelemetry(clock, altitude_source="local_position")
    assert tel.vehicle() is None and not tel.in_air
    tel.on_position(_position(1.0, 2.0, -3.0))
    tel.on_armed(True)
    tel.on_landed_state(2)
    v = tel.vehicle()
    assert v is not None and v.t_s == 5.0 and v.pos_ned_m == (1.0, 2.0, -3.0)
    assert v.altitude_m == 3.0 and v.armed and not v.landed and tel.in_air
    tel.on_landed_state(1)
    v = tel.vehicle()
    assert v is not None and v.landed and tel.on_ground and not tel.in_air


def test_altitude_from_a_fresh_distance_sensor_else_from_local_position() -> None:
    clock = LockstepClock(0.0)
    tel = MavsdkTelemetry(clock, distance_sensor_timeout_s=0.5)
    tel.on_range(NS(current_distance_m=1.25, minimum_distance_m=0.1, maximum_distance_m=8.0))
    tel.on_range(NS(current_distance_m=9.0, minimum_distance_m=0.1, maximum_distance_m=8.0))
    tel.on_position(_position(0.0, 0.0, -2.0))
    v = tel.vehicle()
    assert v is not None and v.altitude_m == 1.25  # out-of-range reading ignored
    clock.advance_to(0.6)
    tel.on_position(_position(0.0, 0.0, -2.0))
    v = tel.vehicle()
    assert v is not None and v.altitude_m == 2.0  # range is 0.6 s old: stale


def test_a_range_just_below_its_minimum_is_the_ground_not_px4s_drifted_height() -> None:
    """Issue 9: PX4 SIH at rest reads -0.035 m (minimum 0). Dropped, the altitude became
    PX4's EKF height, 2.3 m with the vehicle on the floor, and take-off was "done" at once."""
    clock = LockstepClock(0.0)
    tel = MavsdkTelemetry(clock, distance_sensor_timeout_s=0.5)
    tel.on_position(_position(0.0, 0.0, -2.3))  # PX4's z on the floor, as measured
    tel.on_range(NS(current_distance_m=-0.035, minimum_distance_m=0.0, maximum_distance_m=100.0))
    v = tel.vehicle()
    assert v is not None and v.altitude_m == 0.0
    clock.advance_to(0.7)  # a reading far below the minimum is no reading: stale, PX4's z
    tel.on_range(NS(current_distance_m=-0.5, minimum_distance_m=0.0, maximum_distance_m=100.0))
    tel.on_position(_position(0.0, 0.0, -2.3))
    v = tel.vehicle()
    assert v is not None and v.altitude_m == 2.3


def test_a_wrapped_small_negative_range_is_the_ground() -> None:
    """DISTANCE_SENSOR carries uint16 cm: -0.07 m sent unclamped arrives as 655.29 m, above
    the sensor's maximum. Read as the ground, not dropped (then PX4's drifted z flew)."""
    clock = LockstepClock(0.0)
    tel = MavsdkTelemetry(clock, distance_sensor_timeout_s=0.5)
    tel.on_position(_position(0.0, 0.0, -2.3))
    tel.on_range(NS(current_distance_m=655.29, minimum_distance_m=0.0, maximum_distance_m=40.0))
    v = tel.vehicle()
    assert v is not None and v.altitude_m == 0.0
    clock.advance_to(0.7)  # a real far-out-of-range reading is still no reading
    tel.on_range(NS(current_distance_m=600.0, minimum_distance_m=0.0, maximum_distance_m=40.0))
    tel.on_position(_position(0.0, 0.0, -2.3))
    v = tel.vehicle()
    assert v is not None and v.altitude_m == 2.3


@pytest.mark.parametrize("roll_deg", [0.0, 20.0, -35.0])
def test_hover_specific_force_gives_zero_vertical_acceleration_at_any_roll(
    roll_deg: float,
) -> None:
    tel = MavsdkTelemetry(LockstepClock())
    r = math.radians(roll_deg)
    tel.on_attitude(NS(roll_deg=roll_deg, pitch_deg=0.0, yaw_deg=10.0))
    tel.on_imu(_imu(0.0, 0.0, -GRAVITY_MPS2 / math.cos(r)))  # thrust holds the weight
    assert tel.accel_up_mps2 == pytest.approx(0.0, abs=1e-9)
    tel.on_imu(_imu(0.0, 0.0, 0.0))  # free fall: the accelerometer reads nothing
    assert tel.accel_up_mps2 == pytest.approx(-GRAVITY_MPS2)


def _target(**fields: object) -> NS:
    return NS(fields_json=json.dumps(fields))


def test_landing_target_in_local_ned_becomes_heading_frame_and_bad_ones_are_counted() -> None:
    tel = MavsdkTelemetry(LockstepClock(2.0))
    tel.on_landing_target(_target(x=1.0, y=0.0, z=0.0, frame=MAV_FRAME_LOCAL_NED,
                                  position_valid=1))
    assert tel.target is None and tel.dropped_targets == 1  # no pose yet
    tel.on_position(_position(0.0, 0.0, -2.0))
    tel.on_attitude(NS(roll_deg=0.0, pitch_deg=0.0, yaw_deg=90.0))  # facing east
    tel.on_landing_target(_target(x=0.0, y=3.0, z=0.0, frame=MAV_FRAME_LOCAL_NED,
                                  position_valid=1))
    assert tel.target is not None and tel.target.t_s == 2.0 and tel.target.valid
    fwd, right, down = tel.target.pad_rel_heading_m
    assert (fwd, right, down) == pytest.approx((3.0, 0.0, 2.0), abs=1e-9)  # ahead, below
    tel.on_landing_target(NS(fields_json="{not json"))
    tel.on_landing_target(_target(x=0.0, y=3.0, z=0.0, frame=MAV_FRAME_LOCAL_NED,
                                  position_valid=0))
    assert tel.dropped_targets == 3
