"""Composition root: build a :class:`~aerolearn.daemon.service.Daemon` from an :class:`AppConfig`.

This is the only place that knows which backend classes exist; everything else talks to
the Protocols. Hardware packages are imported by the registries only for the backends the
configuration names.
"""

from __future__ import annotations

import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

from aerolearn.control import BASELINES
from aerolearn.core.clock import Clock, LockstepClock, RealClock
from aerolearn.core.errors import ConfigError
from aerolearn.cues import make_cue_sink
from aerolearn.daemon.service import Daemon
from aerolearn.daemon.settings import AppConfig
from aerolearn.data.recorder import Recorder
from aerolearn.gamepads import make_gamepad
from aerolearn.learning.policy_runtime import PolicyRuntime


def pin_threads(n: int) -> None:
    """One BLAS/torch thread by default: on 2 cores more threads made the batched forward
    ~6× slower (docs/design.md §8), and the trainer process needs the other core."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, str(n))
    import torch

    torch.set_num_threads(n)


def _clock_for(cfg: AppConfig) -> Clock:
    lockstep = cfg.link_type == "sim" and getattr(cfg.link, "pacing", "") == "lockstep"
    return LockstepClock() if lockstep else RealClock()


def _gamepad_for(cfg: AppConfig, link: Any) -> Any:
    if cfg.gamepad.type != "sim_pilot":
        return make_gamepad(cfg.gamepad)
    from sitl.pilot import SimulatedPilot

    # the simulator's truth, the pad camera's beside a real link, or a link's own mocap
    # view of the flight (ROSflight)
    sim = getattr(link, "sim", None)
    truth = getattr(link, "pilot_truth", None) or (
        sim.truth if sim is not None else getattr(link, "truth", None))
    if truth is None:
        raise ConfigError("gamepad.type", "'sim_pilot' needs a simulated world to watch: the "
                          "in-process simulator (link.type = 'sim'), the pad camera beside a "
                          "real link ([truth] source = 'pad_camera') or a ROSflight mocap "
                          "bridge; use 'pygame' otherwise", source=cfg.source)
    pilot = SimulatedPilot(cfg.pilot, cfg.gamepad.shape, seed=cfg.run.seed)
    return make_gamepad(cfg.gamepad, pilot=pilot, truth=truth)


def _link_for(cfg: AppConfig, clock: Clock, link_cls: Any = None) -> Any:
    """The configured link (or ``link_cls`` built the same way); beside a real one, wrapped
    with the pad camera's truth."""
    link_cls = link_cls or cfg.link_classes()[1]
    link = link_cls(cfg.link, clock, tick_hz=cfg.run.tick_hz, seed=cfg.run.seed)
    if cfg.truth.source == "pad_camera":
        if cfg.link_type == "sim":
            raise ConfigError("truth.source", "'pad_camera' is for a real link; the 'sim' "
                              "link has its own truth", source=cfg.source)
        from aerolearn.links.truth_link import PadTruthLink

        link = PadTruthLink(link, cfg.truth, clock)
    return link


def _view_for(cfg: AppConfig) -> Any:
    """The ground-station view's server, its socket bound, or None (``[view]``)."""
    if not cfg.view.enabled:
        return None
    from aerolearn.daemon.view import ViewServer

    return ViewServer(cfg.view)


def _data_dir_error(cfg: AppConfig, root: Path, exc: OSError) -> ConfigError:
    where = exc.filename or root
    return ConfigError("run.data_dir", f"{str(root)!r} is not a writable folder ({where}: "
                       f"{exc.strerror or exc})", source=cfg.source)


@asynccontextmanager
async def open_daemon(
    cfg: AppConfig,
    data_dir: str | Path | None = None,
    *,
    gamepad: Any = None,
    cues: Any = None,
    link_cls: Any = None,
) -> AsyncIterator[Daemon]:
    """Build every part, recover the dataset, load the last good policy; close on exit.

    ``gamepad`` / ``cues`` / ``link_cls`` (a class built like the configured link's)
    replace the configured backends (tests, tools)."""
    pin_threads(cfg.run.torch_threads)
    root = Path(data_dir or cfg.run.data_dir)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _data_dir_error(cfg, root, exc) from None
    clock = _clock_for(cfg)
    link = _link_for(cfg, clock, link_cls)
    gamepad = gamepad if gamepad is not None else _gamepad_for(cfg, link)
    try:
        cues = cues if cues is not None else make_cue_sink(cfg.cues)
    except ConfigError as exc:  # e.g. no GPIO pin library: say which file chose gpiozero
        raise ConfigError(exc.key, exc.detail, source=exc.source or cfg.source) from None
    try:
        recorder = Recorder.open(root / "dataset", cfg.features.n_inputs, cfg.journal,
                                 fps=cfg.run.tick_hz, state_names=cfg.features.input_names,
                                 lockstep=clock.lockstep,
                                 flight_logs=cfg.run.flight_log_mcap)
    except OSError as exc:
        raise _data_dir_error(cfg, root, exc) from None
    policy = PolicyRuntime(cfg, root / "policies")
    await policy.start()
    baselines = {name: cls() for name, cls in BASELINES.items()}
    daemon = Daemon(cfg, clock=clock, link=link, gamepad=gamepad, cues=cues,
                    recorder=recorder, policy=policy, baselines=baselines)
    bind = getattr(gamepad, "bind_cue", None)
    if bind is not None:  # the simulated pilot watches the cue the daemon shows
        bind(lambda: daemon.cue)
    view = None
    try:
        daemon.view = view = _view_for(cfg)  # a busy port is refused before the link connects
        await link.connect()
        yield daemon
    finally:
        if view is not None:
            view.close()
        await policy.aclose()
        await recorder.aclose()


def with_overrides(cfg: AppConfig, **sections: Any) -> AppConfig:
    """A copy of ``cfg`` with whole sections replaced (tests, CLI flags)."""
    return replace(cfg, **sections)
