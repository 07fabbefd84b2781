"""``aerolearn rosflight setup``: make a ROSflight board ready for sessions, once per board.

The firmware's defaults cannot arm (PRIMARY_MIXER 255, FAILSAFE_THR -1, uncalibrated IMU and
baro) and leave the RC switches unmapped. This command, against the board of a config's
``[link]`` (``type = "rosflight"``):

1. greets the board (HEARTBEAT) and settles its dialect, as the link does;
2. reads every parameter of :data:`SESSION_PARAMS` (plus ``--set NAME=VALUE`` overrides)
   and sets those that differ;
3. runs the accelerometer and baro calibrations (ROSFLIGHT_CMD; vehicle level and still);
4. saves with WRITE_PARAMS, and reports each change, each calibration and the board's error
   flags afterwards.

Every wait is bounded; a board that does not answer is one clear line and exit 2.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from aerolearn.core.config import from_mapping, load_toml
from aerolearn.core.errors import ConfigError, LinkError
from aerolearn.links.mavlink_target import parse_udp_url
from aerolearn.links.rosflight.board import BoardClient, BoardEndpoint, error_names
from aerolearn.links.rosflight.link_config import RosflightLinkConfig

#: what a session needs: quad-X mixer, a valid failsafe throttle, 8 RC channels with the arm
#: switch on channel 4 and one override switch (attitude + throttle) on channel 5, and no
#: throttle-stick cap on the offboard throttle
SESSION_PARAMS: dict[str, float] = {
    "PRIMARY_MIXER": 2, "FAILSAFE_THR": 0.3, "RC_NUM_CHN": 8, "RC_ARM_CHN": 4,
    "RC_ATT_OVRD_CHN": 5, "RC_THR_OVRD_CHN": 5, "TAKE_MIN_THR": 0,
}
#: reported, not changed (the link reads RC_MAX_THR and scales its throttle by it)
REPORTED_PARAMS = ("RC_MAX_THR", "OFFBOARD_TIMEOUT")
UNCALIBRATED_IMU = 0x20  # ROSFLIGHT_ERROR_UNCALIBRATED_IMU
CALIBRATIONS = (("ACCEL", "ROSFLIGHT_CMD_ACCEL_CALIBRATION"),
                ("BARO", "ROSFLIGHT_CMD_BARO_CALIBRATION"))


@dataclass
class SetupReport:
    """What setup found and did."""

    dialect: str = ""
    version: str = ""
    changed: list[tuple[str, float, float]] = field(default_factory=list)  # name, old, new
    unchanged: list[tuple[str, float]] = field(default_factory=list)
    calibrated: list[str] = field(default_factory=list)
    errors_after: str = ""

    def lines(self) -> list[str]:
        out = [f"board: ROSflight {self.dialect}.x dialect, version {self.version or '?'}"]
        out += [f"set {n}: {_num(old)} -> {_num(new)}" for n, old, new in self.changed]
        out += [f"ok  {n} = {_num(v)}" for n, v in self.unchanged]
        out += [f"calibrated {c}" for c in self.calibrated]
        out.append(f"parameters written; board error flags now: {self.errors_after}")
        return out


def parse_overrides(items: Sequence[str]) -> dict[str, float]:
    """``NAME=VALUE`` items (``--set``) as a mapping; bad ones are a ConfigError on --set."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number) or len(name.strip()) > 16:
            raise ConfigError("--set", "expects NAME=NUMBER (a board parameter)", value=item)
        out[name.strip().upper()] = number
    return out


def link_config(path: str) -> RosflightLinkConfig:
    """The ``[link]`` table of ``path``, which must be a ROSflight link."""
    table = dict(load_toml(path).get("link", {}))
    if table.pop("type", None) != "rosflight":
        raise ConfigError("link.type", "must be \"rosflight\" for 'aerolearn rosflight setup'",
                          source=path)
    return from_mapping(RosflightLinkConfig, table, prefix="link", source=path)


async def setup_board(cfg: RosflightLinkConfig, wanted: dict[str, float], *,
                      calibrate: bool = True, calib_timeout_s: float = 10.0) -> SetupReport:
    """Check and set ``wanted`` on the board, calibrate, write; see the module docstring."""
    url = parse_udp_url(f"udpin:{cfg.bind}", key="bind", allow_remote=cfg.allow_remote)
    peer = parse_udp_url(f"udpin:{cfg.board}", key="board", allow_remote=cfg.allow_remote)
    client: BoardClient
    ep = BoardEndpoint(cfg.dialect, url, lambda m: client.on_message(m),
                       system_id=cfg.system_id, component_id=cfg.component_id, peer=peer.addr)
    client = BoardClient(ep, cfg.board_system_id)
    await ep.open()
    beat = asyncio.create_task(_heartbeats(client))
    try:
        await _until(lambda: client.status is not None, cfg.connect_timeout_s,
                     "no ROSflight board status (is it running, and [link] board/bind right?)")
        report = SetupReport(dialect=ep.version or "?")
        with contextlib.suppress(LinkError):
            await client.command(ep.d.ROSFLIGHT_CMD_SEND_VERSION, cfg.param_timeout_s)
        report.version = client.version_text or ""
        for name, value in wanted.items():
            old = await client.get_param(name, cfg.param_timeout_s)
            if math.isclose(old, value, abs_tol=1e-6):
                report.unchanged.append((name, old))
            else:
                new = await client.set_param(name, value, cfg.param_timeout_s)
                report.changed.append((name, old, new))
        for name in REPORTED_PARAMS:
            with contextlib.suppress(LinkError):
                report.unchanged.append((name, await client.get_param(name,
                                                                      cfg.param_timeout_s)))
        for label, cmd in CALIBRATIONS if calibrate else ():
            if not await client.command(getattr(ep.d, cmd), calib_timeout_s):
                raise LinkError("rosflight", f"{label} calibration refused by the board "
                                "(vehicle level and still, disarmed?)")
            if label == "ACCEL":  # acknowledged at the start; done when the flag clears
                await _until(lambda: client.status is not None and
                             not client.status.error_code & UNCALIBRATED_IMU, calib_timeout_s,
                             "accelerometer calibration did not finish")
            report.calibrated.append(label)
        if not await client.command(ep.d.ROSFLIGHT_CMD_WRITE_PARAMS, calib_timeout_s):
            raise LinkError("rosflight", "WRITE_PARAMS refused by the board")
        client.status = None
        await _until(lambda: client.status is not None, 2.0, "no status after writing")
        report.errors_after = error_names(client.status.error_code)
        return report
    finally:
        beat.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await beat
        ep.close()
        await asyncio.sleep(0)  # let the transport release the port (a link may bind it next)


def cmd_setup(config: str, overrides: Sequence[str], *, calibrate: bool = True) -> int:
    """The CLI entry: print the report; errors propagate as AerolearnError (exit 2)."""
    cfg = link_config(config)
    wanted = {**SESSION_PARAMS, **parse_overrides(overrides)}
    report = asyncio.run(setup_board(cfg, wanted, calibrate=calibrate))
    print("\n".join(report.lines()))
    return 0


async def _heartbeats(client: BoardClient) -> None:
    while True:
        client.heartbeat()
        await asyncio.sleep(1.0)


async def _until(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    t_end = loop.time() + timeout_s
    while not cond():
        if loop.time() >= t_end:
            raise LinkError("rosflight", f"{what} within {timeout_s} s")
        await asyncio.sleep(0.02)


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:g}"
