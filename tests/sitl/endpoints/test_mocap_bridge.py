"""The rf_sil mocap/pad bridge and the session runner's pure parts (no rf_sil needed)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

from aerolearn.core.errors import ConfigError
from sitl.endpoints.mocap_bridge import MocapBridge, MocapBridgeConfig, parse_truth
from sitl.endpoints.rf_sil_session import dump_toml, landing_summary, session_config
from sitl.world.pad import PadConfig
from sitl.world.sensors import SensorConfig

ROOT = Path(__file__).resolve().parents[3]


def frame(t: float, n: float, e: float, h: float, vd: float = 0.0) -> bytes:
    return f"T {t:.6f} {n:.5f} {e:.5f} {-h:.5f} 0 0 {vd:.5f} 1 0 0 0".encode()


def test_truth_datagrams_parse_and_garbage_is_counted() -> None:
    t = parse_truth(frame(1.5, 0.2, -0.3, 1.0, 0.1))
    assert t is not None and t.pos_ned_m == (0.2, -0.3, -1.0) and t.height_m == 1.0
    for bad in (b"", b"T 1 2 3", b"X 1 2 3 4 5 6 7 8 9 10 11", b"T 1 2 3 4 5 6 7 8 9 10 nan"):
        assert parse_truth(bad) is None


def bridge(**kw: Any) -> MocapBridge:
    return MocapBridge(MocapBridgeConfig(truth_bind="127.0.0.1:1", mocap_url="udpout:127.0.0.1:9",
                                         latency_s=0.0, **kw))


def test_touchdowns_are_scored_against_the_moving_pad() -> None:
    b = bridge(pad=PadConfig(motion="line", speed_mps=0.5, heading_rad=0.0, height_m=0.0))
    b.datagram_received(frame(10.0, 0.0, 0.0, 1.5), ("x", 0))
    b.start_pad()  # the pad moves north at 0.5 m/s from t = 10 s
    for i in range(1, 41):  # 4 s: descend from 1.5 m to the floor at (2.0, 0.1)
        t = 10.0 + 0.1 * i
        b.datagram_received(frame(t, 2.0, 0.1, max(0.12, 1.5 - 0.05 * i), 0.4), ("x", 0))
    b.datagram_received(b"garbage", ("x", 0))
    (out,) = b.outcomes
    assert b.frames == 41 and b.malformed == 1
    # touchdown (height <= 0.16) at i = 27, t = 12.7 s: pad at north 1.35 m
    assert out.landed and out.x_m == pytest.approx(2.0 - 0.5 * 2.7, abs=1e-6)
    assert out.y_m == pytest.approx(0.1) and out.r_m == pytest.approx(math.hypot(0.65, 0.1))
    assert out.duration_s == pytest.approx(2.7, abs=1e-6)  # from t = 10.0 (above 0.3 m)


def test_dropouts_and_noise_follow_the_sensor_config() -> None:
    b = bridge(dropout_prob=0.3, sensors=SensorConfig(mocap_pos_noise_m=0.01), seed=5)
    sent: list[tuple[Any, ...]] = []
    b._send = lambda *frame_: sent.append(frame_)  # type: ignore[method-assign]
    for i in range(1000):
        b.datagram_received(frame(0.01 * i, 1.0, 2.0, 1.0), ("x", 0))
    assert 200 < b.dropped < 400 and len(sent) == 1000 - b.dropped
    errs = [p[1][0] - 1.0 for p in sent]
    sd = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert 0.008 < sd < 0.012


def test_bridge_config_names_bad_keys() -> None:
    with pytest.raises(ConfigError) as err:
        MocapBridgeConfig(dropout_prob=1.5)
    assert err.value.key == "dropout_prob"


def test_session_config_rewrites_the_ports_and_stays_valid_toml(tmp_path: Path) -> None:
    ports = {"companion": 40001, "board": 40002, "mocap": 40003}
    out = session_config(str(ROOT / "configs" / "rosflight-sil.toml"), ports,
                         tmp_path / "s.toml")
    data = tomllib.loads(out.read_text())
    assert data["link"]["bind"] == "127.0.0.1:40001" and data["link"]["board"] == \
        "127.0.0.1:40002" and data["link"]["mocap"]["url"] == "udpin:127.0.0.1:40003"
    original = tomllib.loads((ROOT / "configs" / "rosflight-sil.toml").read_text())
    assert data["policy"] == original["policy"] and data["session"] == original["session"]
    assert tomllib.loads(dump_toml({"a": [1, 2.5], "b": {"c": "x\"y", "d": True}})) == \
        {"a": [1, 2.5], "b": {"c": "x\"y", "d": True}}


def test_landing_summary_groups_touchdowns_by_phase() -> None:
    class Touchdown:
        def __init__(self, r: float) -> None:
            self.r_m = r

    flights = [Touchdown(0.1), Touchdown(0.3), Touchdown(0.2)]
    lines = landing_summary(flights, [("demo", 2), ("rollout", 1), ("rai", 1)])
    assert lines[0].startswith("demo") and "r mean 0.200 m" in lines[0] and "sd 0.141" in lines[0]
    assert "r mean 0.200 m" in lines[1] and "sd 0.000" in lines[1] and len(lines) == 2
