"""The README's screenshot of the ground-station view (docs/view.png), from a live session.

A short SITL session (configs/sitl.toml; 2 demonstrations → training → 1 rollout → 1
intervention episode, real-time pacing so the page follows the flight as an operator sees
it) with ``[view] enabled`` on a free port, in a temporary data dir; the page is opened in
headless Chromium by tools/browser/view_page.mjs (installed by ``make setup``), which saves
the PNG once a policy is flying, 4 s into the episode after 3 stored outcomes.

    .venv/bin/python tools/view_screenshot.py [--out docs/view.png] [--pacing lockstep]
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.daemon.view_state import ViewConfig
from aerolearn.experiments.session import run_phases, static_protocol

SCRIPT = Path(__file__).with_name("browser") / "view_page.mjs"


async def _shoot(out: Path, pacing: str, root: Path, node: str) -> int:
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(
        cfg,
        link=replace(cfg.link, pacing=pacing, sim=replace(cfg.link.sim, max_episode_s=10.0)),
        session=replace(cfg.session, demos=2, rollouts=1, intervention_episodes=1,
                        final_rollouts=False, live_status=False),
        trainer=replace(cfg.trainer, initial_epochs=10, intervention_epochs=5),
        view=ViewConfig(enabled=True, port=0, rate_hz=10.0),
    )
    async with open_daemon(cfg, root) as d:
        assert d.view is not None
        proc = await asyncio.create_subprocess_exec(
            node, str(SCRIPT), d.view.url, "--screenshot", str(out), "--after", "3",
            "--min-ep-s", "4",
            "--timeout-s", "300", stdout=asyncio.subprocess.DEVNULL)
        try:
            async def session(dd: Any) -> None:
                async with asyncio.timeout(60.0):
                    while not dd.view.clients and proc.returncode is None:
                        await asyncio.sleep(0.05)
                await run_phases(dd, static_protocol(cfg), seed=0)

            await d.run(session)
        finally:
            async with asyncio.timeout(30.0):
                await proc.wait()
    return proc.returncode or 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/view.png"),
                    help="PNG to write (default docs/view.png)")
    ap.add_argument("--pacing", choices=("realtime", "lockstep"), default="realtime",
                    help="simulator pacing (default realtime)")
    args = ap.parse_args()
    node = shutil.which("node")
    if node is None or not (SCRIPT.parent / "node_modules").is_dir():
        print("view_screenshot: needs node and tools/browser/node_modules (make setup)",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        rc = asyncio.run(_shoot(args.out.resolve(), args.pacing, Path(tmp), node))
    if rc != 0 or not args.out.exists():
        print(f"view_screenshot: the browser exited {rc}; no screenshot", file=sys.stderr)
        return 1
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
