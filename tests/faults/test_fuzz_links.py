"""MAVLink fuzzing of the daemon's link side: the UDP MAVLink parse path
(aerolearn/links/mavlink_target.py's UdpMavlink, under both the common MAVLink 2 dialect and
the ROSflight board dialect), the LANDING_TARGET/mocap source and the ROSflight link's
receive path (aerolearn/links/rosflight_link.py) while its control step runs.

Each gets paced hostile datagrams (wire faults; LANDING_TARGET, LOCAL_POSITION_NED,
ATTITUDE_QUATERNION, SMALL_RANGE, SMALL_IMU with NaN/±inf/±1e30/±3.4e38 in one field):
no exception escapes into the event loop, every refused datagram moves a counter, and what
the daemon would read (latest_vehicle, latest_target) and the OFFBOARD_CONTROL the link
sends stay finite and in range after every datagram.
"""

from __future__ import annotations

import math
from typing import Any

from fuzz_targets import board_link_templates, link_check, mocap_templates
from mavlink_fuzz import Fuzzer, raw_socket, send_paced
from pymavlink.dialects.v20 import common as m

from aerolearn.core.clock import RealClock
from aerolearn.links.mavlink_target import (
    MavlinkTargetConfig,
    MavlinkTargetSource,
    VehiclePose,
)
from aerolearn.links.rosflight.dialect import load_dialect
from aerolearn.links.rosflight.link_config import RosflightLinkConfig
from aerolearn.links.rosflight_link import RosflightLink


def _source_drops(src: MavlinkTargetSource) -> int:
    w = src.endpoint.counters
    return w.malformed + w.unknown + src.foreign + src.rejected_frame + src.bad_values


async def test_landing_target_source_refuses_and_counts_hostile_datagrams(
        free_port: Any, loop_errors: list[Any]) -> None:
    port = free_port()
    pose = VehiclePose((0.0, 0.0, -1.5), 0.05, -0.05, 0.3)
    src = MavlinkTargetSource(MavlinkTargetConfig(url=f"udpin:127.0.0.1:{port}"), RealClock(),
                              lambda: pose)
    sock = await raw_socket()
    await src.open()
    violations: list[str] = []
    try:
        fz = Fuzzer(m, mocap_templates(m), seed=5, sysid=42, compid=1)
        t = await send_paced(fz.cases(1500), lambda b: sock.sendto(b, ("127.0.0.1", port)),
                             lambda: src.endpoint.counters.datagrams, lambda: _source_drops(src),
                             check=link_check(_SourceView(src), violations))
    finally:
        sock.close()
        src.close()
    assert not t.missed, [(c.kind, c.what) for c in t.missed[:10]]
    assert t.dropped["hostile"] > 100 and t.accepted["benign"] + t.accepted["hostile"] > 100
    assert src.bad_values > 100 and src.endpoint.counters.malformed > 500
    assert not violations, violations[:5]
    assert src.latest_target() is not None and src.latest_local_position() is not None
    assert not loop_errors, loop_errors[:3]


class _SourceView:
    """A target source seen like a link: its mocap position as the vehicle state."""

    def __init__(self, src: MavlinkTargetSource) -> None:
        self.src = src

    def latest_vehicle(self) -> Any:
        from aerolearn.core.types import VehicleState

        lp = self.src.latest_local_position()
        return None if lp is None else VehicleState(lp.t_s, lp.pos_ned_m, lp.vel_ned_mps, 0.0,
                                                    -lp.pos_ned_m[2])

    def latest_target(self) -> Any:
        return self.src.latest_target()


def _link_drops(link: RosflightLink) -> int:
    w = link.endpoint.counters
    return w.malformed + w.unknown + link.foreign + link.bad_values + _source_drops(link.mocap)


async def test_rosflight_link_receive_path_under_hostile_board_and_mocap(
        free_port: Any, wait: Any, loop_errors: list[Any]) -> None:
    d = load_dialect("2")
    bind, mocap = free_port(), free_port()
    board = await raw_socket()  # the "board": fuzzes the link and collects its commands
    cfg = RosflightLinkConfig(bind=f"127.0.0.1:{bind}", board=f"127.0.0.1:{board.port}",
                              dialect="2",
                              mocap=MavlinkTargetConfig(url=f"udpin:127.0.0.1:{mocap}"))
    link = RosflightLink(cfg, RealClock())
    mocap_sock = await raw_socket()
    await link.endpoint.open()
    await link.mocap.open()
    violations: list[str] = []
    check = link_check(link, violations)
    try:
        mfz = Fuzzer(m, mocap_templates(m), seed=6, sysid=42, compid=1, weights={"benign": 1})
        await send_paced(mfz.cases(20), lambda b: mocap_sock.sendto(b, ("127.0.0.1", mocap)),
                         lambda: link.mocap.endpoint.counters.datagrams, lambda: 0)
        link._active = True  # flying offboard: every attitude runs the control step
        templates = board_link_templates(d)
        fz = Fuzzer(d, templates, seed=7, sysid=1, compid=250)
        cases = fz.cases(1500)
        keep = Fuzzer(m, mocap_templates(m), seed=8, sysid=42, compid=1, weights={"benign": 1})

        n_mocap = [20]

        def send(data: bytes) -> None:  # a good attitude goes first: the control step runs
            board.sendto(data, ("127.0.0.1", bind))
            mocap_sock.sendto(keep.pack(mocap_templates(m)[0].make(keep.rng)),
                              ("127.0.0.1", mocap))  # fresh mocap: the control step runs
            n_mocap[0] += 1

        t = await send_paced(cases, send, lambda: link.endpoint.counters.datagrams,
                             lambda: _link_drops(link), check=check, keepalive_s=0.0,
                             keepalive=lambda: fz.pack(templates[0].make(keep.rng)))
        await wait(lambda: link.mocap.endpoint.counters.datagrams >= n_mocap[0], 30,
                   "every mocap datagram read: from here each one's effect is its own")
        mt = await send_paced(Fuzzer(m, mocap_templates(m), seed=9, sysid=42,
                                     compid=1).cases(1000),
                              lambda b: mocap_sock.sendto(b, ("127.0.0.1", mocap)),
                              lambda: link.mocap.endpoint.counters.datagrams,
                              lambda: _link_drops(link), check=check)
    finally:
        board.close()
        mocap_sock.close()
        await link.close()
    assert not t.missed and not mt.missed, [(c.kind, c.what) for c in (t.missed + mt.missed)[:10]]
    assert link.bad_values > 100 and t.dropped["hostile"] > 100, t.line()
    assert not violations, violations[:5]
    parser = d.MAVLink(None, 1, 250)
    parser.robust_parsing = True
    sent = [x for raw in board.received for x in parser.parse_buffer(raw) or []
            if x.get_type() == "OFFBOARD_CONTROL"]
    assert link.commands_sent > 50 and len(sent) > 50
    assert all(math.isfinite(v) and abs(v) <= 1.0 for x in sent for v in x.u), sent[:3]
    assert not loop_errors, loop_errors[:3]
