"""PX4 failsafe parameters: what the report line says, and the config checks of them."""

from __future__ import annotations

import pytest

from aerolearn.core.config import from_mapping
from aerolearn.core.errors import ConfigError
from aerolearn.links.mavsdk_config import MavsdkLinkConfig
from aerolearn.links.px4_failsafe import mismatches, offboard_loss_action, report_line

PX4_DEFAULTS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0, "NAV_RCL_ACT": 2.0,
                "COM_DISARM_LAND": 2.0, "COM_OBC_LOSS_T": 5.0}  # as read from PX4 SIH


def test_px4_defaults_mean_return_and_are_flagged() -> None:
    """COM_OBL_RC_ACT 0 (Position) needs manual control; without it NAV_RCL_ACT 2 acts."""
    assert offboard_loss_action(PX4_DEFAULTS) == "Return (NAV_RCL_ACT)"
    line = report_line(PX4_DEFAULTS, {})
    assert "COM_OBL_RC_ACT=0 (Position)" in line and "NAV_RCL_ACT=2 (Return)" in line
    assert "offboard loss -> Return (NAV_RCL_ACT) 1 s after the last setpoint" in line
    assert "WARNING" in line and "DIFFERS" not in line


def test_shipped_land_setting_reports_what_was_set_and_what_differs() -> None:
    values = {**PX4_DEFAULTS, "COM_OBL_RC_ACT": 4.0}
    assert offboard_loss_action(values) == "Land"
    line = report_line(values, {"COM_OBL_RC_ACT": 4.0}, ("COM_OBL_RC_ACT",))
    assert line.endswith("; set COM_OBL_RC_ACT") and "WARNING" not in line
    want = {"COM_OBL_RC_ACT": 5.0, "COM_OF_LOSS_T": 1.0}
    assert mismatches(values, want) == {"COM_OBL_RC_ACT": 5.0}
    assert "DIFFERS from [link] failsafe_params: COM_OBL_RC_ACT wanted 5" in report_line(
        values, want)


def test_unread_parameters_show_as_unknown() -> None:
    """A vehicle that does not answer (ArduPilot, the SITL emulation for some)."""
    values = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0, "NAV_RCL_ACT": None}
    line = report_line(values, {"NAV_RCL_ACT": 2.0})
    assert "NAV_RCL_ACT=?" in line and "COM_OBC_LOSS_T=?" in line
    assert "offboard loss -> Hold" in line and "NAV_RCL_ACT wanted 2" in line
    assert offboard_loss_action({"COM_OBL_RC_ACT": None}) == "unknown"


@pytest.mark.parametrize(("table", "key"), [
    ({"failsafe_params": {"COM_OBL_RC_ACTION": 4}}, "link.failsafe_params.COM_OBL_RC_ACTION"),
    ({"failsafe_params": {"COM_OBL_RC_ACT": 4.5}}, "link.failsafe_params.COM_OBL_RC_ACT"),
    ({"failsafe_params": {"NAV_RCL_ACT": 4}}, "link.failsafe_params.NAV_RCL_ACT"),
    ({"failsafe_params": {"COM_OF_LOSS_T": -1.0}}, "link.failsafe_params.COM_OF_LOSS_T"),
    ({"on_shutdown": "rtl"}, "link.on_shutdown"),
    ({"on_land_timeout": "crash"}, "link.on_land_timeout"),
    ({"land_below_m": -0.1}, "link.land_below_m"),
    ({"disarm_timeout_s": 0.0}, "link.disarm_timeout_s"),
])
def test_bad_link_settings_name_their_key(table: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as err:
        from_mapping(MavsdkLinkConfig, table, prefix="link")
    assert err.value.key == key
