"""``aerolearn fly``: field mode, the long-running daemon the operator drives from the gamepad.

The configured link and data dir, a pygame gamepad (the simulated pilot of a SITL config
has no buttons, so it is replaced, and said so), the in-process SITL paced in real time (a
person flies it); then :class:`~aerolearn.experiments.field_session.FieldSession` until
SIGINT/SIGTERM (exit 130, everything saved). The scripted session stays ``aerolearn run``.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from aerolearn.commands import _configure
from aerolearn.core.config import check_writable_dir
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import AppConfig
from aerolearn.daemon.status import LiveStatus
from aerolearn.experiments.field_session import FieldRecord, FieldSession


def field_config(cfg: AppConfig) -> tuple[AppConfig, list[str]]:
    """``cfg`` made fit for a person at a gamepad, and what was changed (one note each)."""
    notes = []
    if cfg.gamepad.type == "sim_pilot":
        cfg = replace(cfg, gamepad=replace(cfg.gamepad, type="pygame"))
        notes.append("gamepad: pygame, the config's sim_pilot has no buttons")
    if cfg.link_type == "sim" and getattr(cfg.link, "pacing", "") == "lockstep":
        cfg = replace(cfg, link=replace(cfg.link, pacing="realtime"))
        notes.append("SITL paced in real time, the config's lockstep is for scripts")
    return cfg, notes


async def cmd_fly(path: str, data_dir: str | None, seed: int | None) -> int:
    """Run field mode until a signal; exit status 130 then (0 is never reached by design)."""
    cfg, notes = field_config(_configure(path, data_dir, seed))
    root = Path(cfg.run.data_dir)
    key, source = ("--data-dir", "") if data_dir is not None else ("run.data_dir", cfg.source)
    check_writable_dir(key, root, source)
    changed = "".join(f"; {n}" for n in notes)
    print(f"aerolearn fly: {cfg.source} — link {cfg.link_type}, data in {root}{changed}",
          flush=True)
    live = LiveStatus() if cfg.session.live_status else None

    def out(line: str) -> None:
        if live is not None:
            live.clear()
        print(line, flush=True)

    async with open_daemon(cfg) as daemon:
        session = FieldSession(daemon, cfg, out=out)
        if live is not None:
            daemon.on_tick = lambda d, sample: live.tick(sample, d.cue, d.phase)
        await daemon.run(session.run)
    if live is not None:
        live.clear()
    print(closing_line(session.record, daemon.policy.version), flush=True)
    if daemon.recorder.data_lost:
        print(f"aerolearn fly: flight data lost: {daemon.recorder.data_lost}", file=sys.stderr)
        return 1
    return 130


def closing_line(rec: FieldRecord, version: int) -> str:
    """The session in one line: episodes, kept, discarded, trainings, what flies."""
    accepted = sum(t.accepted for t in rec.trainings)
    policy = f"policy v{version}" if version >= 0 else "no policy"
    return (f"aerolearn fly: stopped; {len(rec.episodes)} episodes flown, {len(rec.kept)} kept, "
            f"{len(rec.discarded)} discarded; {len(rec.trainings)} trainings "
            f"({accepted} accepted); {policy}; data saved")
