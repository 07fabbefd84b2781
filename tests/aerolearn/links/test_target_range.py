"""Range checks on the pad measurement: a finite but absurd LANDING_TARGET (seen: 1e30 m,
which landed the vehicle 4.5 m off the pad) is rejected and counted, not flown to."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest

from aerolearn.core.clock import RealClock
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import TargetState
from aerolearn.daemon.envelope import EnvelopeConfig
from aerolearn.daemon.episode import TargetRangeCheck
from aerolearn.links.mavlink_target import (
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    MAX_TARGET_RANGE_M,
    MavlinkTargetConfig,
    MavlinkTargetSource,
    UdpMavlink,
    VehiclePose,
    envelope_range_m,
    landing_target_to_heading,
    parse_udp_url,
)

LEVEL = VehiclePose((1.0, 2.0, -1.5), 0.0, 0.0, 0.4)


@pytest.mark.parametrize("frame", [MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED])
def test_absurd_finite_targets_give_no_measurement(frame: int) -> None:
    assert landing_target_to_heading(frame, (1e30, 0.0, 1.0), LEVEL) is None
    assert landing_target_to_heading(frame, (0.0, -1e30, 1e30), LEVEL) is None
    assert landing_target_to_heading(frame, (MAX_TARGET_RANGE_M + 5, 0.0, 0.0), LEVEL) is None
    near = landing_target_to_heading(frame, (2.0, 1.0, 1.5), LEVEL)
    assert near is not None and math.hypot(*near) < 10.0


def test_the_envelope_bound_grows_with_the_fence_and_ceiling() -> None:
    env = EnvelopeConfig()
    bound = envelope_range_m(env.geofence_half_m, env.ceiling_m)
    inside = math.hypot(2 * env.geofence_half_m, 2 * env.geofence_half_m, env.ceiling_m)
    assert bound == pytest.approx(2 * inside) and bound < MAX_TARGET_RANGE_M
    assert envelope_range_m(20.0, 10.0) > bound


async def test_target_source_rejects_and_counts_an_absurd_landing_target(
        free_port: Any) -> None:
    """Real pymavlink LANDING_TARGETs over loopback UDP into the source."""
    from pymavlink.dialects.v20 import common as mavlink2

    port = free_port()
    src = MavlinkTargetSource(MavlinkTargetConfig(url=f"udpin:127.0.0.1:{port}"),
                              RealClock(), lambda: LEVEL)
    sender = UdpMavlink(mavlink2.MAVLink(None, 1, 1), parse_udp_url(f"udpout:127.0.0.1:{port}"),
                        lambda _: None)
    await src.open()
    await sender.open()

    def target(x: float, y: float, z: float) -> Any:
        return mavlink2.MAVLink_landing_target_message(
            0, 0, MAV_FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0, 0.0, x, y, z, position_valid=1)

    async def arrived(n: int) -> None:
        async with asyncio.timeout(5.0):
            while src.endpoint.counters.messages < n:
                await asyncio.sleep(0.01)

    try:
        sender.send(target(1e30, 0.0, 0.0))  # absurd: refused before any frame conversion
        await arrived(1)
        assert src.bad_values == 1 and src.latest_target() is None
        sender.send(target(2.0, 1.0, 0.0))
        await arrived(2)
        t = src.latest_target()
        assert t is not None and math.hypot(*t.pad_rel_heading_m) < 3.0
        sender.send(target(1.0, 500.0, 0.0))  # finite, but farther than max_range_m
        await arrived(3)
        assert src.rejected_range == 1 and src.latest_target() == t  # the good one stays
        assert src.rejected_frame == 0
    finally:
        sender.close()
        src.close()


def test_max_range_is_checked() -> None:
    with pytest.raises(ConfigError, match="max_range_m"):
        MavlinkTargetConfig(max_range_m=0.0)


def test_the_daemon_drops_targets_beyond_its_envelope_whatever_the_link() -> None:
    """The daemon-side check (any link): beyond the envelope's bound → no measurement,
    counted once per sample; NaN is left to the intake (counted there as invalid)."""
    check = TargetRangeCheck(36.0)
    far = TargetState(1.0, (30.0, 25.0, 1.0), True)
    near = TargetState(1.1, (3.0, -2.0, 1.0), True)
    assert check(far) is None and check(far) is None and check.rejected == 1
    assert check(near) == near and check(None) is None
    nan = TargetState(1.2, (math.nan, 0.0, 1.0), True)
    assert check(nan) == nan and check.rejected == 1
