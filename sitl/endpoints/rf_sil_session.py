"""``make run-rosflight``: a whole session on the real ROSflight firmware (rf_sil).

``python -m sitl.endpoints.rf_sil_session --config configs/rosflight-sil.toml``:

1. starts rf_sil (``$AEROLEARN_ROSFLIGHT_SIL`` or ``../shared/rosflight-sil``) on free
   loopback ports with a fresh EEPROM file in a temporary folder;
2. sets the board up (``aerolearn rosflight setup``, a child process), as an operator
   does once per board;
3. runs the mocap/pad feed (:class:`~sitl.endpoints.mocap_bridge.MocapBridge`) and an RC
   safety pilot (:class:`SafetyPilot`) on rf_sil's control port;
4. runs the daemon, ``aerolearn run`` on the config with its ``[link]`` ports rewritten, as
   a child process, and waits for it; then stops everything (rf_sil by its PID) and prints
   the touchdowns measured by mocap truth (landing μ/σ r per phase).

The safety pilot, per episode: override switch on, arm (throttle low), climb to
``HOVER_M`` with the throttle stick; once the link streams OFFBOARD_CONTROL (status
``offboard``) it flips the override switch off — offboard flies; if RC takes over in the
air (OFFBOARD_TIMEOUT) it holds the height it finds; after a touchdown it disarms.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import socket
import statistics
import subprocess
import sys
import tempfile
from collections.abc import AsyncIterator, Mapping
from pathlib import Path
from typing import Any

from aerolearn.core.config import load_toml
from aerolearn.core.errors import AerolearnError
from aerolearn.links.mavlink_target import parse_udp_url
from aerolearn.links.rosflight.board import BoardClient, BoardEndpoint
from sitl.endpoints.mocap_bridge import MocapBridge, MocapBridgeConfig
from sitl.endpoints.ports import free_ports
from sitl.world.pad import PadConfig

ROOT = Path(__file__).resolve().parents[2]
HOVER_M = 1.5
ARM_CH, OVERRIDE_CH, THROTTLE_CH = 4, 5, 2
PORT_KEYS = ("board", "companion", "ctl", "truth", "mirror", "mocap")


def sil_dir() -> Path:
    """The rosflight-sil folder: $AEROLEARN_ROSFLIGHT_SIL or <repo>/../shared/rosflight-sil."""
    return Path(os.environ.get("AEROLEARN_ROSFLIGHT_SIL") or ROOT.parent / "shared" /
                "rosflight-sil")


RF_SIL_OPTIONS = (("--bind", "board"), ("--remote", "companion"), ("--ctl", "ctl"),
                  ("--truth", "truth"), ("--mirror", "mirror"))


def start_rf_sil(sil: Path, mem: Path, ports: Mapping[str, int], log: Path
                 ) -> subprocess.Popen[bytes]:
    """rf_sil with a fresh EEPROM file ``mem`` on loopback ``ports`` (keys: board,
    companion, ctl, truth, mirror), its output to ``log``; stop it with ``kill()``."""
    args = [str(sil / "rf_sil"), "--mem", str(mem)]
    for option, name in RF_SIL_OPTIONS:
        args += [option, f"127.0.0.1:{ports[name]}"]
    with log.open("wb") as out:
        return subprocess.Popen(args, stdout=out, stderr=out)


@contextlib.asynccontextmanager
async def board_monitor(port: int) -> AsyncIterator[BoardClient]:
    """A 2.x BoardClient listening on ``port`` (rf_sil's mirror, or the companion port)."""
    client: BoardClient
    ep = BoardEndpoint("2", parse_udp_url(f"udpin:127.0.0.1:{port}"),
                       lambda m: client.on_message(m), system_id=1, component_id=191,
                       peer=("127.0.0.1", 9))
    client = BoardClient(ep, 1)
    await ep.open()
    try:
        yield client
    finally:
        ep.close()


class SafetyPilot:
    """The RC safety pilot on rf_sil's control port (see the module docstring)."""

    def __init__(self, ctl_port: int, bridge: MocapBridge, board: BoardClient) -> None:
        self.ctl, self.bridge, self.board = ("127.0.0.1", ctl_port), bridge, board
        self.state = "ground"
        self.catches = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._touchdowns = 0
        self._t_state = 0.0
        self.verbose = bool(os.environ.get("AEROLEARN_RF_PILOT_VERBOSE"))

    def send(self, *texts: str) -> None:
        for text in texts:
            self._sock.sendto(text.encode(), self.ctl)

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            while True:
                self.step(loop.time())
                await asyncio.sleep(0.05)
        finally:
            self._sock.close()

    def _to(self, state: str, now: float) -> None:
        if self.verbose:
            print(f"safety pilot {now:.2f}: {self.state} -> {state}", flush=True)
        self.state, self._t_state = state, now

    def step(self, now: float) -> None:
        """One look at the board and the mocap truth; at most one state change."""
        st, truth = self.board.status, self.bridge.latest
        if st is None or truth is None:
            return
        h, s = truth.height_m, self.state
        if s == "ground" and now - self._t_state > 1.0:
            self.send(f"ch {OVERRIDE_CH} 1", "pilot off", f"ch {THROTTLE_CH} 0", f"ch {ARM_CH} 1")
            self._to("arming", now)
        elif s == "arming" and st.armed:
            self.send(f"pilot {HOVER_M}")
            self._to("holding", now)
        elif s == "arming" and now - self._t_state > 5.0:  # refused: switch off, try again
            self.send(f"ch {ARM_CH} 0")
            self._to("ground", now)
        elif s == "holding" and st.offboard and abs(h - HOVER_M) < 0.15:
            self.send(f"ch {OVERRIDE_CH} 0")  # hand over: offboard flies
            self._touchdowns = len(self.bridge.outcomes)
            self._to("offboard", now)
        elif s in ("offboard", "caught") and len(self.bridge.outcomes) > self._touchdowns:
            self.send(f"ch {ARM_CH} 0", "pilot off", f"ch {THROTTLE_CH} 0")  # touchdown
            self._to("disarming", now)
        elif s == "offboard" and st.rc_override and not st.offboard and h > 0.4:
            self.catches += 1  # RC took over in the air: hold there until offboard is back
            self.send(f"pilot {max(0.5, h):.2f}")
            self._to("caught", now)
        elif s == "caught" and st.offboard and not st.rc_override:
            self.send("pilot off")
            self._to("offboard", now)
        elif s == "disarming" and not st.armed:
            self._to("ground", now)


def dump_toml(data: dict[str, Any], prefix: str = "") -> str:
    """A TOML document for nested tables of scalars and arrays (what configs hold)."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for key, table in tables:
        name = f"{prefix}{key}"
        out += f"\n[{name}]\n" + dump_toml(table, f"{name}.")
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def session_config(path: str, ports: dict[str, int], out: Path) -> Path:
    """``path`` with its ``[link]`` ports set to this run's free ports, written to ``out``."""
    data = load_toml(path)
    link = data.setdefault("link", {})
    link["bind"], link["board"] = f"127.0.0.1:{ports['companion']}", f"127.0.0.1:{ports['board']}"
    link.setdefault("mocap", {})["url"] = f"udpin:127.0.0.1:{ports['mocap']}"
    out.write_text(dump_toml(data))
    return out


def landing_summary(outcomes: list[Any], phases: list[tuple[str, int]]) -> list[str]:
    """Touchdowns (mocap truth) in flight order, grouped by phase sizes: μ/σ of r."""
    lines, i = [], 0
    for name, n in phases:
        rs = [o.r_m for o in outcomes[i:i + n]]
        i += n
        if rs:
            sd = statistics.stdev(rs) if len(rs) > 1 else 0.0
            lines.append(f"{name:10s} n={len(rs):2d}  r mean {statistics.mean(rs):.3f} m  "
                         f"sd {sd:.3f} m  (mocap truth)")
    return lines


async def run_session(config: str, data_dir: str | None) -> int:
    sil = sil_dir()
    if not (sil / "rf_sil").exists():
        raise AerolearnError(f"no rf_sil in {sil} (set AEROLEARN_ROSFLIGHT_SIL)")
    ports = dict(zip(PORT_KEYS, free_ports(len(PORT_KEYS)), strict=True))
    with tempfile.TemporaryDirectory(prefix="rf_sil_") as tmp:
        cfg_path = session_config(config, ports, Path(tmp) / "session.toml")
        proc = start_rf_sil(sil, Path(tmp) / "rf_mem.bin", ports, Path(tmp) / "rf_sil.log")
        try:
            rc = await _fly(cfg_path, ports, data_dir)
        finally:
            alive = proc.poll() is None
            proc.kill()
            proc.wait(timeout=5)
        if rc != 0 or not alive:
            tail = (Path(tmp) / "rf_sil.log").read_text(errors="replace").splitlines()[-15:]
            print(f"rf_sil {'running' if alive else f'exited ({proc.returncode})'}; its log "
                  "ends:\n  " + "\n  ".join(tail), file=sys.stderr)
        return rc


async def _fly(cfg_path: Path, ports: dict[str, int], data_dir: str | None) -> int:
    setup = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "aerolearn.cli", "rosflight", "setup", "--config", str(cfg_path))
    if await setup.wait() != 0:
        raise AerolearnError("board setup failed (see above)")
    bridge = MocapBridge(MocapBridgeConfig(
        truth_bind=f"127.0.0.1:{ports['truth']}", mocap_url=f"udpout:127.0.0.1:{ports['mocap']}",
        pad=PadConfig(motion="static", height_m=0.0)))
    await bridge.open()
    try:
        async with board_monitor(ports["mirror"]) as client:
            pilot = SafetyPilot(ports["ctl"], bridge, client)
            pilot_task = asyncio.create_task(pilot.run())
            try:
                cmd = [sys.executable, "-m", "aerolearn.cli", "run", "--config", str(cfg_path)]
                if data_dir:
                    cmd += ["--data-dir", data_dir]
                daemon = await asyncio.create_subprocess_exec(*cmd)
                rc = await daemon.wait()
            finally:
                pilot_task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await pilot_task
    finally:
        bridge.close()
    s = load_toml(str(cfg_path)).get("session", {})
    phases = [("demo", int(s.get("demos", 10))), ("rollout", int(s.get("rollouts", 6))),
              ("intervene", int(s.get("intervention_episodes", 4))),
              ("rai", int(s.get("rollouts", 6)))]
    print(f"\nrf_sil touchdowns (mocap truth): {len(bridge.outcomes)}; RC catches in the air: "
          f"{pilot.catches}")
    print("\n".join(landing_summary(bridge.outcomes, phases)))
    return rc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl.endpoints.rf_sil_session",
                                description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/rosflight-sil.toml")
    p.add_argument("--data-dir", default=None)
    args = p.parse_args(argv)
    try:
        return asyncio.run(run_session(args.config, args.data_dir))
    except AerolearnError as exc:
        print(f"rf_sil session: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())

