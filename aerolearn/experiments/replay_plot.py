"""``aerolearn replay --plot``: recorded vs replayed actions and the uncertainty over time.

One figure, five panels sharing the episode-time axis: each action axis (recorded command,
recorded policy mean, replayed action; human-authority ticks shaded) and the uncertainty
(recorded and, in MC mode, replayed). Agg canvas through ``matplotlib.figure.Figure`` only,
like :mod:`aerolearn.experiments.plots`; the PNG is written whole or not at all.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from aerolearn.core.types import Source
from aerolearn.data.dataset import ACTION_NAMES
from aerolearn.experiments.replay import Replay

DPI = 110


def _shade_human(ax: Axes, t: np.ndarray, human: np.ndarray) -> None:
    """Grey spans where the human had authority."""
    if not human.any():
        return
    edges = np.flatnonzero(np.diff(np.r_[0, human.astype(np.int8), 0]))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.02
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[b - 1] + dt, color="0.88", lw=0, zorder=0)


def plot_replay(r: Replay, path: Path) -> Path:
    """Draw ``r`` to the PNG ``path``; returns it."""
    t = r.t_s - (r.t_s[0] if len(r.t_s) else 0.0)
    human = r.source == Source.HUMAN
    fig = Figure(figsize=(9.0, 10.0))
    axes = fig.subplots(5, 1, sharex=True)
    for k, (ax, name) in enumerate(zip(axes[:4], ACTION_NAMES, strict=True)):
        _shade_human(ax, t, human)
        ax.plot(t, r.command[:, k], color="black", lw=1.4, label="recorded command")
        ax.plot(t, r.recorded_mean[:, k], color="tab:blue", lw=1.0, ls="--",
                label="recorded policy mean")
        ax.plot(t, r.action[:, k], color="tab:orange", lw=1.0, label=f"replayed v{r.version}")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, title="grey: human authority",
                   title_fontsize=8)
    ax = axes[4]
    _shade_human(ax, t, human)
    ax.plot(t, r.recorded_uncertainty, color="tab:blue", lw=1.0, label="recorded")
    if r.uncertainty is not None:
        ax.plot(t, r.uncertainty, color="tab:orange", lw=1.0, label="replayed")
    ax.set_ylabel("uncertainty (m/s)²")
    ax.set_xlabel("episode time (s)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"episode {r.episode} replayed through v{r.version} ({r.mode})")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=DPI, format="png")
    os.replace(tmp, path)
    return path
