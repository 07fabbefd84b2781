"""MAVLink fuzzing of the SITL's PX4-like vehicle (sitl/endpoints/mavlink_vehicle.py).

The vehicle flies OFFBOARD (a zero-velocity setpoint stream keeps it there) while it gets
2000 paced hostile datagrams — MAVLink 1 and 2, random bytes, truncated frames, bad CRCs
and lengths, flipped bits, unknown ids, valid frames with NaN/±inf/±1e30/±3.4e38 in one
float field of SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG, PARAM_SET and LANDING_TARGET,
unknown commands, modes and frames, a LAND addressed to another vehicle — then a flood of
3000 in bursts. Every datagram that must be refused moves a drop counter; the setpoint it
would fly stays finite and in range after every datagram; it keeps its heartbeat and
acknowledges a well-formed command afterwards.
"""

from __future__ import annotations

from typing import Any

from fuzz_targets import fuzz_px4


async def test_px4_endpoint_survives_and_counts_every_hostile_datagram(
        loop_errors: list[Any]) -> None:
    r = await fuzz_px4(2000, seed=11, flood_n=3000)
    t = r.tally
    assert t.sent.total() == 2000
    assert not t.missed, [(c.kind, c.what) for c in t.missed[:10]]
    for kind in ("random", "truncated", "bad_crc", "bad_length", "bit_flip", "unknown_id"):
        assert t.sent[kind] > 50 and t.accepted[kind] == 0, (kind, t.line())
    assert t.dropped["hostile"] > 200 and t.dropped["enum"] > 50, t.line()
    assert not r.violations, r.violations[:5]
    assert r.flooded == 3000
    if r.kernel_dropped is not None:  # every flooded datagram was read or dropped by the kernel
        assert r.flood_received + r.kernel_dropped == r.flooded, r.lines()
        assert r.kernel_dropped == 0 or "kernel_drops=" in r.summary, r.summary
    assert r.alive and r.answered and r.heartbeats_after >= 2, r.lines()
    for key in ("malformed=", "unknown=", "foreign=", "bad_sp=", "unsupported_sp=",
                "unsupported_cmd=", "denied_cmd=", "denied_param="):
        assert key in r.summary, r.summary
    assert not loop_errors, loop_errors[:3]
