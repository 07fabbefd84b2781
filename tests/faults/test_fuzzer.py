"""The fuzzer itself: deterministic by seed, every kind made, wire faults never parse."""

from __future__ import annotations

from fuzz_targets import px4_templates
from mavlink_fuzz import WIRE_KINDS, Fuzzer
from pymavlink.dialects.v20 import common as m

from aerolearn.links.mavlink_target import (
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    VehiclePose,
    WireCounters,
    landing_target_to_heading,
    parse_datagram,
)


def test_same_seed_same_datagrams_other_seed_others() -> None:
    a, b, c = (Fuzzer(m, px4_templates(m), seed=s).cases(500) for s in (3, 3, 4))
    assert a == b
    assert a != c
    kinds = {x.kind for x in a}
    assert set(WIRE_KINDS) | {"hostile", "enum", "benign"} <= kinds
    assert {x.data[0] for x in a if x.kind == "benign"} == {0xFD, 0xFE}  # MAVLink 2 and 1


def test_wire_faults_never_parse_as_a_good_message() -> None:
    mav = m.MAVLink(None, 1, 1)
    mav.robust_parsing = True
    for case in Fuzzer(m, px4_templates(m), seed=1).cases(3000):
        counters = WireCounters()
        good = parse_datagram(mav, case.data, counters)
        if case.kind in WIRE_KINDS:
            assert not good and counters.malformed + counters.unknown > 0, case
        elif case.kind in ("hostile", "enum", "benign"):
            assert len(good) == 1 and counters.malformed == counters.unknown == 0, case


def test_a_1e30_landing_target_is_refused_in_either_frame() -> None:
    pose = VehiclePose((0.0, 0.0, -1.5), 0.0, 0.0, 0.0)
    for frame in (MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED):
        assert landing_target_to_heading(frame, (1e30, 0.0, 1.5), pose) is None
        assert landing_target_to_heading(frame, (0.5, 0.0, 1.5), pose) is not None
