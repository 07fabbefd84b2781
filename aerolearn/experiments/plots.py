"""The experiment's figures, redrawn from its stored episodes (docs/design.md §9, paper's figures).

Reads every finished seed (``DIR/seed_XXX`` with ``done.json``): ``episodes.csv`` and the
Parquet episodes under ``dataset/``; writes into ``DIR``:

``landing_static.png``            mean landing location ±σ per static condition, all seeds
``trajectories_uncertainty.png``  Rollout / intervention / R.A.I. paths coloured by uncertainty
``moving_pad.png``                moving-pad attempts per condition, world frame
``uncertainty_per_episode.png``   mean uncertainty per policy episode in session order
``landing_error_by_seed.png``     μr per seed and static condition, with the paper's μr

Convention: x, y are the vehicle's NED north and east offsets from the pad centre
(``LandingOutcome.x_m``/``y_m``); top-down plots draw east to the right, north up.
Missing conditions, seeds or episodes leave a panel with a note instead of failing.
Only ``matplotlib.figure.Figure`` is used (Agg canvas, no pyplot): no GUI backend, no
global state.

Data loading (seeds, tracks, the points behind each figure) is in
:mod:`aerolearn.experiments.plot_data`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from aerolearn.core.errors import AerolearnError
from aerolearn.experiments import results as res
from aerolearn.experiments.plot_data import (
    SeedRun,
    Track,
    colour_limits,
    finished_seeds,
    load_tracks,
    seed_error_points,
    tick_paths,
    uncertainty_positions,
)

DPI = 150
PAD_CM, BASE_CM, ZOOM_CM = 100.0, 50.0, 30.0
UNCERTAINTY_LABEL = "uncertainty (sum of per-axis variances, m²/s²)"
CMAP = "viridis"
HUMAN_GREY = "0.6"
COLOURS = {  # one colour per condition in every figure (Okabe-Ito based)
    "PID": "#0072B2", "MRAC": "#56B4E9", "LQR": "#009E73", "Demo": "#CC79A7",
    "Rollout": "#D55E00", "Interventions": "#8C564B", "R.A.I.": "#000000",
    "Policy (stationary)": "#E69F00", "Policy (adapted)": "#6A3D9A",
}
SEED_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h")
START: dict[str, Any] = {"marker": "o", "color": "limegreen", "mec": "darkgreen", "ls": "none"}
END: dict[str, Any] = {"marker": "s", "color": "red", "mec": "darkred", "ls": "none"}


# ---- drawing helpers ---------------------------------------------------------------------

def _en(ne: np.ndarray) -> np.ndarray:
    """(north, east) → (east, north): plot coordinates, east right, north up."""
    return ne[:, ::-1]


def _times(f: float) -> str:
    return "n/a" if math.isnan(f) else f"{f:.2f}×"


def _touched(r: res.EpisodeRow) -> bool:
    return r.pad == "static" and r.landed and not (math.isnan(r.x_cm) or math.isnan(r.y_cm))


def _note(ax: Axes, text: str, y: float = 0.5) -> None:
    ax.text(0.5, y, text, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            color="0.25", bbox={"boxstyle": "round", "fc": "0.96", "ec": "0.7"}, zorder=10)


def _squares(ax: Axes, centre_en: tuple[float, float], per_cm: float, cross: bool = True) -> None:
    """Pad square (1 m, solid) and quad-base square (50 cm, dashed); ``per_cm`` units per cm."""
    e, n = centre_en
    for size, style in ((PAD_CM, "-"), (BASE_CM, "--")):
        s = size * per_cm
        ax.add_patch(Rectangle((e - s / 2, n - s / 2), s, s, fill=False, ec="0.35", lw=1.0,
                               ls=style, zorder=1))
    if cross:
        ax.plot([e], [n], marker="+", ms=14, mew=2, color="crimson", ls="none", zorder=6)


def _key(*extra: Line2D, cross: bool = True) -> list[Line2D]:
    """Legend entries for the squares (and the centre cross), after ``extra``."""
    keys = [*extra, Line2D([], [], color="0.35", lw=1, label="pad (1 m square)"),
            Line2D([], [], color="0.35", lw=1, ls="--", label="quad base (50 cm square)")]
    if cross:
        keys.append(Line2D([], [], color="crimson", marker="+", ms=10, mew=2, ls="none",
                           label="pad centre"))
    return keys


def _save(fig: Figure, path: Path) -> Path:
    """Write the PNG whole or not at all (temp file, then replace)."""
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=DPI, format="png")
    os.replace(tmp, path)
    return path


# ---- 1. landing locations, static pad ----------------------------------------------------

def _landing_panel(ax: Axes, rows: Sequence[res.EpisodeRow], lim_cm: float) -> None:
    _squares(ax, (0.0, 0.0), 1.0)
    outside = []
    for c in res.STATIC_ORDER:
        down = [r for r in rows if r.condition == c and _touched(r)]
        if not down:
            continue
        st = res.condition_stats(rows, c, "static")
        ax.scatter([r.y_cm for r in down], [r.x_cm for r in down], s=14, color=COLOURS[c],
                   alpha=0.3, lw=0, zorder=2)
        sx, sy = (0.0 if math.isnan(s) else s for s in st.sigma[:2])
        ax.errorbar(st.mu[1], st.mu[0], xerr=sy, yerr=sx, fmt="o", ms=8, color=COLOURS[c],
                    mec="white", capsize=4, lw=1.6, zorder=4,
                    label=f"{c}: μr {st.mu[2]:.1f} cm, on pad {st.on_pad}/{st.attempts}")
        if max(abs(st.mu[0]), abs(st.mu[1])) > lim_cm:
            outside.append(f"{c} mean (x {st.mu[0]:.0f}, y {st.mu[1]:.0f})")
    if outside:
        _note(ax, "outside this view: " + "; ".join(outside), y=0.05)
    ax.set(xlim=(-lim_cm, lim_cm), ylim=(-lim_cm, lim_cm), aspect="equal",
           xlabel="y: east offset from pad centre (cm)",
           ylabel="x: north offset from pad centre (cm)")
    ax.grid(alpha=0.3)


def landing_figure(runs: Sequence[SeedRun]) -> Figure:
    """Mean landing location ±σ per static condition, pooled over seeds; faint dots = landings."""
    rows = [r for run in runs for r in run.rows]
    down = [r for r in rows if _touched(r) and r.condition in res.STATIC_ORDER]
    extent = max([60.0, *(1.08 * max(abs(r.x_cm), abs(r.y_cm)) for r in down)])
    fig = Figure(figsize=(13.5, 7.0), layout="constrained")
    zoom, full = fig.subplots(1, 2)
    _landing_panel(zoom, rows, ZOOM_CM)
    _landing_panel(full, rows, extent)
    zoom.set_title(f"zoom: ±{ZOOM_CM:.0f} cm around the pad centre")
    full.set_title("whole pad, every touchdown")
    if not down:
        _note(zoom, "no touchdowns on the static pad")
    missing = [c for c in res.STATIC_ORDER if not any(r.condition == c for r in down)]
    handles, _ = zoom.get_legend_handles_labels()
    fig.legend(handles=_key(*handles), loc="outside lower center", ncol=3, fontsize=8)
    extra = f"; no touchdowns: {', '.join(missing)}" if missing else ""
    fig.suptitle(f"Mean landing location ±σ on the static pad, {len(runs)} seed(s) pooled "
                 f"(faint dots = individual touchdowns{extra})", fontsize=11)
    return fig


# ---- 2. trajectories coloured by uncertainty ---------------------------------------------

def _draw_track(ax: Axes, t: Track, norm: Normalize | None) -> None:
    xy = _en(t.rel_ne_m)
    paths = tick_paths(xy)
    style = {"capstyle": "round", "joinstyle": "round"}
    if t.coloured.any() and norm is not None:
        lc = LineCollection(list(paths[t.coloured]), cmap=CMAP, norm=norm, linewidths=2.0,
                            zorder=3, **style)
        lc.set_array(t.uncertainty[t.coloured])
        ax.add_collection(lc)
    if t.human.any():
        ax.add_collection(LineCollection(list(paths[t.human]), colors=HUMAN_GREY, linewidths=3.0,
                                         zorder=2, **style))
    if (other := ~t.coloured & ~t.human).any():
        ax.add_collection(LineCollection(list(paths[other]), colors="black", linewidths=0.8,
                                         linestyles="dotted", zorder=2))
    ax.plot(*xy[0], ms=7, zorder=4, **START)
    ax.plot(*xy[-1], ms=6, zorder=5, **END)


def trajectories_figure(panels: Sequence[tuple[str, Sequence[Track]]], seed: int) -> Figure:
    """Top-down paths relative to the pad, one panel per (title, tracks), ONE colour scale."""
    every = [t for _, ts in panels for t in ts]
    lim = colour_limits(every)
    norm = None if lim is None else Normalize(lim[0], max(lim[1], lim[0] + 1e-12))
    fig = Figure(figsize=(5.0 * len(panels) + 1.5, 6.0), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False, sharex=True, sharey=True)[0]
    ext = 1.08 * max([0.6, *(float(np.abs(t.rel_ne_m).max()) for t in every)])
    for ax, (title, tracks) in zip(axes, panels, strict=True):
        _squares(ax, (0.0, 0.0), 0.01)
        for t in tracks:
            _draw_track(ax, t, norm)
        if not tracks:
            _note(ax, f"no {title} episodes stored")
        elif not any(t.coloured.any() for t in tracks):
            _note(ax, "no policy ticks with an uncertainty")
        n_h = sum(bool(t.human.any()) for t in tracks)
        ax.set_title(f"{title}: {len(tracks)} episodes" + (f", {n_h} with human ticks"
                                                           if n_h else ""))
        ax.set(xlim=(-ext, ext), ylim=(-ext, ext), aspect="equal",
               xlabel="east of pad centre (m)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("north of pad centre (m)")
    if norm is not None:
        fig.colorbar(ScalarMappable(norm=norm, cmap=CMAP), ax=list(axes), shrink=0.85,
                     label=UNCERTAINTY_LABEL)
    keys = [Line2D([], [], label="start", **START), Line2D([], [], label="end", **END)]
    if any(t.human.any() for t in every):
        keys.append(Line2D([], [], color=HUMAN_GREY, lw=3, label="human-flown ticks"))
    if any((~t.coloured & ~t.human).any() for t in every):
        keys.append(Line2D([], [], color="black", lw=0.8, ls="dotted", label="no policy output"))
    fig.legend(handles=_key(*keys), loc="outside lower center", ncol=7, fontsize=8)
    fig.suptitle("Trajectories relative to the pad, coloured by the policy's MC-dropout "
                 f"uncertainty (seed {seed}, truth positions)", fontsize=11)
    return fig


# ---- 3. moving pad -----------------------------------------------------------------------

def _draw_attempt(ax: Axes, t: Track, colour: str) -> None:
    v, p = _en(t.vehicle_ne_m), _en(t.pad_ne_m)
    ax.plot(p[:, 0], p[:, 1], color="0.55", ls="--", lw=1.0, zorder=1)
    ax.plot(v[:, 0], v[:, 1], color=colour, lw=1.4, zorder=2)
    _squares(ax, (float(p[-1, 0]), float(p[-1, 1])), 0.01, cross=False)
    for xy, size in ((v, 7), (p, 5)):
        ax.plot(*xy[0], ms=size, zorder=4, **START)
        ax.plot(*xy[-1], ms=size, zorder=4, **END)
    if t.landed:
        ax.plot(*v[-1], marker="*" if t.on_pad else "X", color="gold" if t.on_pad else "black",
                mec="black", ms=13 if t.on_pad else 9, ls="none", zorder=5)


def moving_figure(tracks: Mapping[str, Sequence[Track]], seed: int) -> Figure:
    """Moving-pad attempts per condition in the world frame: vehicle and pad paths."""
    every = [t for ts in tracks.values() for t in ts]
    veh = np.vstack([_en(t.vehicle_ne_m) for t in every]) if every else np.zeros((1, 2))
    lo, hi = veh.min(axis=0) - 0.8, veh.max(axis=0) + 0.8  # the vehicles set the view
    h_in = float(np.clip(3.4 * (hi[1] - lo[1]) / (hi[0] - lo[0]), 2.5, 8.0))
    fig = Figure(figsize=(3.6 * len(res.MOVING_ORDER) + 0.5, h_in + 2.0), layout="constrained")
    axes = fig.subplots(1, len(res.MOVING_ORDER), squeeze=False, sharex=True, sharey=True)[0]
    for ax, c in zip(axes, res.MOVING_ORDER, strict=True):
        ts = tracks.get(c, ())
        for t in ts:
            _draw_attempt(ax, t, COLOURS[c])
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="east (m)")
        far = [t for t in ts if not (lo[1] <= t.pad_ne_m[-1, 0] <= hi[1])]
        if not ts:
            _note(ax, f"no {c} attempts stored")
        elif far:
            _note(ax, f"pad path continues to north {max(t.pad_ne_m[-1, 0] for t in far):.1f} m",
                  y=0.96)
        ax.set_title(f"{c}\n{sum(t.on_pad for t in ts)}/{len(ts)} landed on the pad",
                     fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("north (m)")
    keys = [Line2D([], [], color="0.3", lw=1.4, label="vehicle path"),
            Line2D([], [], color="0.55", lw=1, ls="--", label="pad centre path"),
            Line2D([], [], label="start", **START), Line2D([], [], label="end", **END),
            Line2D([], [], marker="*", color="gold", mec="black", ms=12, ls="none",
                   label="touchdown on pad"),
            Line2D([], [], marker="X", color="black", ls="none", label="touchdown off pad")]
    fig.legend(handles=_key(*keys, cross=False), loc="outside lower center", ncol=8, fontsize=8)
    fig.suptitle(f"Moving pad, world frame: attempts per controller (seed {seed}; pad squares "
                 "drawn where the pad was at the end)", fontsize=11)
    return fig


# ---- 4. uncertainty per episode ----------------------------------------------------------

def _phase_bands(ax: Axes, pos: dict[int, tuple[int, str]]) -> None:
    """Shade and name each run of consecutive positions of one phase."""
    blocks: list[tuple[str, int, int]] = []  # phase, first x, last x
    for x, phase in sorted(pos.values()):
        if blocks and blocks[-1][0] == phase:
            blocks[-1] = (phase, blocks[-1][1], x)
        else:
            blocks.append((phase, x, x))
    for k, (phase, a, b) in enumerate(blocks):
        if k % 2:
            ax.axvspan(a - 0.5, b + 0.5, color="0.93", zorder=0)
        ax.text((a + b) / 2, 1.01, phase, transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=8)


def uncertainty_figure(runs: Sequence[SeedRun]) -> Figure:
    """Mean policy uncertainty per episode in flying order, one line per seed, by phase."""
    fig = Figure(figsize=(12, 6.0), layout="constrained")
    ax = fig.subplots()
    pos = uncertainty_positions(runs)
    _phase_bands(ax, pos)
    seen: set[str] = set()
    for run in runs:
        rows = sorted((r for r in run.rows if r.episode_index in pos),
                      key=lambda r: r.episode_index)
        ax.plot([pos[r.episode_index][0] for r in rows], [r.mean_uncertainty for r in rows],
                color="0.6", lw=0.9, zorder=1)
        for r in rows:
            ax.plot(pos[r.episode_index][0], r.mean_uncertainty, ls="none", ms=6, zorder=3,
                    marker="o" if r.pad == "static" else "^", mec="white",
                    color=COLOURS.get(r.condition, "tab:gray"),
                    label=None if r.phase in seen else f"{r.phase} ({r.condition}, {r.pad} pad)")
            seen.add(r.phase)
    if not pos:
        _note(ax, "no episode with policy ticks")
    ax.set_xlim(-0.7, max(len(pos), 1) - 0.3)
    ax.set_xlabel("policy-flown episode, in session order (demonstrations and baselines omitted)")
    ax.set_ylabel(f"mean {UNCERTAINTY_LABEL}", fontsize=9)
    ax.grid(alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="0.6", lw=0.9, label=f"one line per seed ({len(runs)})"))
    fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=4)
    factors = ", ".join(f"seed {run.seed} {_times(res.reduction_factor(run.rows))}" for run in runs)
    fig.suptitle("Mean uncertainty per episode (policy ticks). Rollout → R.A.I. reduction "
                 f"factor: {factors}", fontsize=11)
    return fig


# ---- 5. μr per seed ----------------------------------------------------------------------

def seed_error_figure(runs: Sequence[SeedRun]) -> Figure:
    """μr per seed for each static condition, the across-seed mean ± sd and the paper's μr ± σr."""
    pts = seed_error_points(runs)
    fig = Figure(figsize=(10, 5.8), layout="constrained")
    ax = fig.subplots()
    offsets = np.linspace(-0.12, 0.12, len(runs)) if len(runs) > 1 else np.zeros(1)
    for i, c in enumerate(res.STATIC_ORDER):
        for j, run in enumerate(runs):
            if run.seed in pts[c]:
                ax.plot(i + offsets[j], pts[c][run.seed], ls="none", ms=7, color=COLOURS[c],
                        marker=SEED_MARKERS[j % len(SEED_MARKERS)], mec="white", zorder=3)
        if vals := list(pts[c].values()):
            sd = res.std(vals) if len(vals) > 1 else 0.0
            ax.errorbar(i + 0.3, res.mean(vals), yerr=sd, fmt="_", ms=16, color="black",
                        capsize=4, zorder=4)
        else:
            ax.text(i, 0.5, "no touchdowns", transform=ax.get_xaxis_transform(), ha="center",
                    fontsize=8, color="0.3", rotation=90)
        (_, _, mu_r), (_, _, sd_r) = res.PAPER[c]
        ax.errorbar(i - 0.3, mu_r, yerr=sd_r, fmt="D", mfc="none", mec="0.45", ecolor="0.45",
                    ms=8, capsize=3, zorder=2)
    ax.set_xticks(range(len(res.STATIC_ORDER)), list(res.STATIC_ORDER))
    ax.set(xlim=(-0.6, len(res.STATIC_ORDER) - 0.4), ylim=(0.0, None),
           ylabel="μr: mean radial landing error (cm)")
    ax.grid(alpha=0.3, axis="y")
    keys = [Line2D([], [], marker=SEED_MARKERS[j % len(SEED_MARKERS)], color="0.4", ls="none",
                   label=f"seed {run.seed}") for j, run in enumerate(runs[:10])]
    keys += [Line2D([], [], marker="_", ms=14, color="black", ls="none",
                    label="mean ± sd across seeds (right)"),
             Line2D([], [], marker="D", mfc="none", mec="0.45", ls="none",
                    label="paper μr ± σr (left)")]
    ax.legend(handles=keys, fontsize=8, ncol=2, loc="upper left")
    ax.set_title(f"Radial landing error per seed on the static pad ({len(runs)} seed(s); "
                 "colour = condition, marker = seed)", fontsize=11)
    return fig


# ---- entry points ------------------------------------------------------------------------

def plot_experiment(out: Path) -> list[Path]:
    """Draw every figure of the experiment in ``out`` from its finished seeds; the PNG paths."""
    out = Path(out)
    runs = finished_seeds(out)
    if not runs:
        raise AerolearnError(f"{out}: no finished seed to plot (expected seed_XXX/ folders with "
                             "done.json and episodes.csv, as `aerolearn experiment` writes)")
    first = next((r for r in runs if r.seed == 0), runs[0])
    panels = [(c, load_tracks(first, c, "static")) for c in ("Rollout", "Interventions", "R.A.I.")]
    moving = {c: load_tracks(first, c, "moving") for c in res.MOVING_ORDER}
    if not any(t for _, t in panels) and not any(moving.values()):
        raise AerolearnError(f"{first.root / 'dataset'}: no stored episodes to draw the "
                             "trajectory figures from; nothing written (plot needs the seeds' "
                             "datasets as `aerolearn experiment` leaves them)")
    figures = {
        "landing_static.png": landing_figure(runs),
        "trajectories_uncertainty.png": trajectories_figure(panels, first.seed),
        "moving_pad.png": moving_figure(moving, first.seed),
        "uncertainty_per_episode.png": uncertainty_figure(runs),
        "landing_error_by_seed.png": seed_error_figure(runs),
    }
    return [_save(fig, out / name) for name, fig in figures.items()]


def cmd_plot(directory: str) -> int:
    """``aerolearn plot DIR``: redraw the figures and print their paths."""
    for p in plot_experiment(Path(directory)):
        print(p)
    return 0
