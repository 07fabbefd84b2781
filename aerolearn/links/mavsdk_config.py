"""``[link]`` settings of the MAVSDK link (PX4; ArduPilot untested), checked at load time.

Kept apart from :mod:`aerolearn.links.mavsdk_link` so that loading a configuration never
imports ``mavsdk``. configs/px4.toml documents every key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from aerolearn.core.config import check_choice, check_positive, check_range, check_unit_limit
from aerolearn.core.errors import ConfigError
from aerolearn.links.mavlink_target import LOOPBACK_HOSTS
from aerolearn.links.px4_failsafe import check_expected


@dataclass(frozen=True)
class MavsdkLinkConfig:
    """``[link]`` table for ``type = "mavsdk"`` (see configs/px4.toml for every key)."""

    url: str = "udpin://127.0.0.1:14540"
    allow_remote: bool = False
    connect_timeout_s: float = 10.0
    retries: int = 2
    retry_delay_s: float = 1.0
    health_timeout_s: float = 15.0
    command_timeout_s: float = 5.0
    command_retries: int = 2
    start: Literal["auto", "takeoff", "attach"] = "auto"
    takeoff_timeout_s: float = 30.0
    fly_to_start: bool = True
    start_tolerance_m: float = 0.25
    start_timeout_s: float = 30.0
    setpoint_rate_hz: float = 50.0
    setpoint_timeout_s: float = 0.5
    landing_target: Literal["mavlink", "none"] = "mavlink"
    altitude_source: Literal["distance_sensor", "local_position"] = "distance_sensor"
    distance_sensor_timeout_s: float = 0.5
    # End of an episode: below land_below_m (altitude as above; 0 = only PX4's landed state)
    # the episode is over and the link switches to LAND (PX4's land detector does not fire
    # under offboard velocity setpoints near the ground), then waits for PX4's landed state
    # (land_timeout_s) and its auto-disarm (disarm_timeout_s, then a disarm command).
    land_below_m: float = 0.3
    land_timeout_s: float = 30.0
    disarm_timeout_s: float = 5.0
    on_land_timeout: Literal["land", "hold", "disarm"] = "land"
    disarm_at_end: bool = True
    link_lost_s: float = 1.0  # no telemetry this long: the link counts as lost
    on_shutdown: Literal["land", "hold"] = "land"  # daemon exit (SIGINT/SIGTERM) in the air
    # PX4 failsafe parameters read at connect: expected values (name -> value) are checked,
    # and set on the vehicle when set_failsafe_params is true; "off" skips the whole read.
    # Defaults expect and set nothing (configs/px4.toml ships COM_OBL_RC_ACT = 4, set).
    failsafe_params: dict[str, float] = field(default_factory=dict)
    set_failsafe_params: bool = False
    failsafe_check: Literal["on", "off"] = "on"

    def __post_init__(self) -> None:
        _check_url(self.url, self.allow_remote)
        for key in ("connect_timeout_s", "health_timeout_s", "command_timeout_s",
                    "takeoff_timeout_s", "start_tolerance_m", "start_timeout_s",
                    "distance_sensor_timeout_s", "land_timeout_s", "setpoint_timeout_s",
                    "link_lost_s", "disarm_timeout_s"):
            check_positive(key, getattr(self, key))
            check_unit_limit(key, getattr(self, key))
        for key, hi in (("setpoint_timeout_s", 5.0), ("link_lost_s", 30.0),
                        ("distance_sensor_timeout_s", 5.0), ("start_tolerance_m", 10.0)):
            check_range(key, getattr(self, key), None, hi, "a landing session's scale")
        check_range("retries", self.retries, 0, 100)
        check_range("command_retries", self.command_retries, 0, 10)
        check_range("retry_delay_s", self.retry_delay_s, 0.0, 60.0)
        check_range("setpoint_rate_hz", self.setpoint_rate_hz, 2.5, 200.0)
        check_range("land_below_m", self.land_below_m, 0.0, 5.0)
        check_choice("start", self.start, ("auto", "takeoff", "attach"))
        check_choice("landing_target", self.landing_target, ("mavlink", "none"))
        check_choice("altitude_source", self.altitude_source,
                     ("distance_sensor", "local_position"))
        check_choice("on_land_timeout", self.on_land_timeout, ("land", "hold", "disarm"))
        check_choice("on_shutdown", self.on_shutdown, ("land", "hold"))
        check_choice("failsafe_check", self.failsafe_check, ("on", "off"))
        check_expected(self.failsafe_params)


def _check_url(url: str, allow_remote: bool) -> None:
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in ("udpin", "udpout", "tcpin", "tcpout", "serial"):
        raise ConfigError("url", f"got {url!r}; expected udpin://H:P, udpout://H:P, "
                          "tcpin://H:P, tcpout://H:P or serial:///dev/X:BAUD")
    if scheme != "serial":
        host = rest.rsplit(":", 1)[0]
        if not allow_remote and host not in LOOPBACK_HOSTS:
            raise ConfigError("url", f"host {host!r} is not loopback; set allow_remote = true")
