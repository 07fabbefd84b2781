"""``[link]`` settings of the ROSflight link (see configs/rosflight.toml)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from aerolearn.control.reef import ReefConfig
from aerolearn.core.config import check_choice, check_positive, check_range, check_unit_limit
from aerolearn.links.mavlink_target import MavlinkTargetConfig, parse_udp_url


def _mocap_default() -> MavlinkTargetConfig:
    return MavlinkTargetConfig(url="udpin:127.0.0.1:14530")


@dataclass(frozen=True)
class RosflightLinkConfig:
    """``[link]`` table for ``type = "rosflight"`` (see configs/rosflight.toml)."""

    bind: str = "127.0.0.1:14520"
    board: str = "127.0.0.1:14525"
    allow_remote: bool = False
    system_id: int = 1
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: the companion
    board_system_id: int = 1
    dialect: Literal["auto", "1", "2"] = "auto"
    offboard_rate_hz: float = 100.0
    param_timeout_s: float = 1.0
    mocap: MavlinkTargetConfig = field(default_factory=_mocap_default)
    reef: ReefConfig = field(default_factory=ReefConfig)
    connect_timeout_s: float = 5.0
    board_timeout_s: float = 5.0  # no board HEARTBEAT this long: the link is lost
    state_timeout_s: float = 0.3
    max_dt_s: float = 0.1
    setpoint_timeout_s: float = 0.5
    altitude_source: Literal["range", "mocap"] = "range"
    hold_action: Literal["rc", "hover"] = "rc"
    attach_timeout_s: float = 0.0  # start_episode waits this long for the RC pilot (0: not)
    attach_altitude_m: float = 0.0  # ... to hold the vehicle at least this high, and still
    fly_to_start: bool = False
    start_gain_per_s: float = 0.8
    start_speed_mps: float = 0.5
    start_tolerance_m: float = 0.25
    start_timeout_s: float = 30.0
    land_speed_mps: float = 0.3
    landed_altitude_m: float = 0.17
    landed_speed_mps: float = 0.05  # ... and |vertical speed| below this (no longer sinking)
    landed_hold_s: float = 0.3  # ... for this long
    land_timeout_s: float = 60.0
    disarm_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        parse_udp_url(f"udpin:{self.bind}", key="bind", allow_remote=self.allow_remote)
        parse_udp_url(f"udpin:{self.board}", key="board", allow_remote=self.allow_remote)
        for key in ("system_id", "component_id", "board_system_id"):
            check_range(key, getattr(self, key), 1, 255)
        for key in ("connect_timeout_s", "board_timeout_s", "state_timeout_s", "max_dt_s",
                    "setpoint_timeout_s",
                    "start_gain_per_s",
                    "start_speed_mps", "start_tolerance_m", "start_timeout_s",
                    "land_speed_mps", "landed_altitude_m", "landed_speed_mps", "landed_hold_s",
                    "land_timeout_s",
                    "disarm_timeout_s"):
            check_positive(key, getattr(self, key))
            check_unit_limit(key, getattr(self, key))
        for key, hi in (("state_timeout_s", 5.0), ("max_dt_s", 1.0), ("setpoint_timeout_s", 5.0),
                        ("start_tolerance_m", 10.0), ("landed_altitude_m", 5.0),
                        ("start_gain_per_s", 10.0)):
            check_range(key, getattr(self, key), None, hi, "a landing session's scale")
        check_choice("altitude_source", self.altitude_source, ("range", "mocap"))
        check_range("attach_timeout_s", self.attach_timeout_s, 0.0, 600.0)
        check_range("attach_altitude_m", self.attach_altitude_m, 0.0, 100.0)
        check_choice("dialect", self.dialect, ("auto", "1", "2"))
        check_range("offboard_rate_hz", self.offboard_rate_hz, 20.0, 400.0)
        check_positive("param_timeout_s", self.param_timeout_s)
        check_range("param_timeout_s", self.param_timeout_s, None, 30.0, "s")
        check_choice("hold_action", self.hold_action, ("rc", "hover"))
