"""MAVLink fuzzing of the SITL's ROSflight board (sitl/endpoints/rosflight_vehicle.py).

The board flies offboard (a hover OFFBOARD_CONTROL stream) while it gets 1500 paced hostile
datagrams in its dialect (1.x or 2.x; MAVLink 1 wire, so MAVLink 2 frames are malformed to
it): wire faults, OFFBOARD_CONTROL with NaN/±inf/±1e30/±3.4e38 in one channel or an
unknown mode, PARAM_SET with hostile values or unknown names, unknown ROSFLIGHT_CMDs, other
senders — then a flood of 2000. Every refused datagram is counted, nothing non-finite or
absurd is flown or stored as a parameter, and the board still answers a PARAM_REQUEST_READ.
"""

from __future__ import annotations

from typing import Any

import pytest
from fuzz_targets import fuzz_board


@pytest.mark.parametrize("dialect", ["1", "2"])
async def test_rosflight_board_survives_and_counts_every_hostile_datagram(
        dialect: str, loop_errors: list[Any]) -> None:
    r = await fuzz_board(1500, seed=23, dialect=dialect, flood_n=2000)
    t = r.tally
    assert t.sent.total() == 1500
    assert not t.missed, [(c.kind, c.what) for c in t.missed[:10]]
    for kind in ("random", "truncated", "bad_crc", "bad_length", "bit_flip", "unknown_id"):
        assert t.sent[kind] > 30 and t.accepted[kind] == 0, (kind, t.line())
    assert t.dropped["hostile"] > 100 and t.dropped["enum"] > 30, t.line()
    assert not r.violations, r.violations[:5]
    if r.kernel_dropped is not None:
        assert r.flood_received + r.kernel_dropped == r.flooded, r.lines()
        assert r.kernel_dropped == 0 or "kernel_drops=" in r.summary, r.summary
    assert r.alive and r.answered and r.heartbeats_after >= 2, r.lines()
    for key in ("malformed=", "foreign=", "rejected_mode=", "bad_values=", "denied="):
        assert key in r.summary, r.summary
    assert not loop_errors, loop_errors[:3]
