"""PX4's failsafe parameters the daemon relies on: what they mean, checks, one report line.

Pure functions (no ``mavsdk``): :class:`aerolearn.links.mavsdk_link.MavsdkLink` reads the
values at connect through MAVSDK's param plugin and hands them here. Meanings from PX4's
parameter reference and measured on PX4 SIH (../shared/px4-sitl): when the offboard
setpoint stream stops, PX4 keeps flying the last setpoint for COM_OF_LOSS_T, then takes
COM_OBL_RC_ACT; its actions 0-2 need manual control, without which PX4 falls back to
NAV_RCL_ACT (default 2: Return).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from aerolearn.core.errors import ConfigError

# name -> is it an integer parameter
PARAMS: dict[str, bool] = {  # read in this order, the most important first
    "COM_OF_LOSS_T": False,  # s: offboard setpoint age counted as lost
    "COM_OBL_RC_ACT": True,  # offboard-loss action
    "NAV_RCL_ACT": True,  # manual-control-loss action (the fallback of the above)
    "COM_DISARM_LAND": False,  # s: auto-disarm after landing (<= 0: never)
    "COM_OBC_LOSS_T": False,  # s: onboard-computer link-loss timeout
}
OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land",
               5: "Hold", 6: "Terminate", 7: "Disarm"}
RCL_ACTIONS = {0: "Disabled", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate",
               6: "Disarm"}
NEEDS_MANUAL = (0, 1, 2)  # COM_OBL_RC_ACT values that fall back to NAV_RCL_ACT without RC
SAFE_LOSS_ACTIONS = ("Land", "Hold")  # what the README promises on a dead companion


def check_expected(expected: Mapping[str, float]) -> None:
    """``failsafe_params`` from the config: known names, whole numbers and known actions."""
    for name, value in expected.items():
        key = f"failsafe_params.{name}"
        if name not in PARAMS:
            raise ConfigError(key, f"not a checked parameter; allowed: {', '.join(PARAMS)}")
        if not math.isfinite(value):
            raise ConfigError(key, f"must be finite, got {value!r}")
        if PARAMS[name] and value != int(value):
            raise ConfigError(key, f"must be a whole number, got {value!r}")
        table = {"COM_OBL_RC_ACT": OBL_ACTIONS, "NAV_RCL_ACT": RCL_ACTIONS}.get(name)
        if table is not None and int(value) not in table:
            raise ConfigError(key, f"got {value!r}; allowed: "
                              + ", ".join(f"{k} ({v})" for k, v in table.items()))
        if not PARAMS[name] and value < 0:
            raise ConfigError(key, f"must be >= 0, got {value!r}")


def mismatches(values: Mapping[str, float | None], expected: Mapping[str, float]
               ) -> dict[str, float]:
    """The expected parameters the vehicle does not have (name -> wanted value)."""
    out = {}
    for name, want in expected.items():
        got = values.get(name)
        if got is None or not math.isclose(got, want, rel_tol=1e-6, abs_tol=1e-6):
            out[name] = want
    return out


def offboard_loss_action(values: Mapping[str, float | None]) -> str:
    """What PX4 does when the offboard stream stops, with no manual control (a companion
    computer's usual case), e.g. "Land", or "Return (NAV_RCL_ACT)"."""
    obl, rcl = values.get("COM_OBL_RC_ACT"), values.get("NAV_RCL_ACT")
    if obl is None:
        return "unknown"
    if int(obl) in NEEDS_MANUAL:
        if rcl is None:
            return "unknown (NAV_RCL_ACT)"
        return f"{RCL_ACTIONS.get(int(rcl), str(int(rcl)))} (NAV_RCL_ACT)"
    return OBL_ACTIONS.get(int(obl), str(int(obl)))


def _fmt(name: str, value: float | None) -> str:
    if value is None:
        return f"{name}=?"
    if PARAMS[name]:
        table = OBL_ACTIONS if name == "COM_OBL_RC_ACT" else RCL_ACTIONS
        return f"{name}={int(value)} ({table.get(int(value), '?')})"
    return f"{name}={value:g}"


def report_line(values: Mapping[str, float | None], expected: Mapping[str, float],
                set_names: tuple[str, ...] = ()) -> str:
    """One log line: every value, the offboard-loss behaviour, what was set or differs."""
    parts = [_fmt(n, values.get(n)) for n in PARAMS]
    action = offboard_loss_action(values)
    loss_t = values.get("COM_OF_LOSS_T")
    after = f" {loss_t:g} s after the last setpoint" if loss_t is not None else ""
    line = f"PX4 failsafe: {' '.join(parts)}; offboard loss -> {action}{after}"
    if set_names:
        line += f"; set {', '.join(set_names)}"
    diff = mismatches(values, expected)
    if diff:
        line += "; DIFFERS from [link] failsafe_params: " + ", ".join(
            f"{n} wanted {v:g}" for n, v in diff.items())
    if action.split(" ")[0] not in SAFE_LOSS_ACTIONS:
        line += "; WARNING: a dead daemon does not make PX4 land or hold"
    return line
