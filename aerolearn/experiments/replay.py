"""``aerolearn replay EPISODE``: a recorded episode's observations through a stored policy.

Each tick's recorded policy input (``observation.state``) goes through the policy; the
report gives, per action axis, the RMS difference between the policy's action and the
recorded command (the executed action, after the envelope), split by who had authority
(human / policy / baseline / failsafe ticks), and against the policy mean the daemon
recorded; ``--plot`` draws recorded vs replayed actions and the uncertainty over time.

What the daemon records on a policy tick is the **MC-dropout mean** of T passes
(``[policy] mc_samples``, 1000) over a mask bank drawn afresh at every episode start, not a
single dropout-off pass. Hence two replay modes:

* dropout off (default, ``--mc-samples 0``): the deterministic forward pass. It differs
  from the recorded mean by the network's dropout bias (E[f(x, mask)] ≠ f(x) for a
  nonlinear f), which no tolerance bounds a priori; measured on the test session's policy
  v1: at most 0.095 m/s forward, about 1 recorded σ.
* ``--mc-samples T``: T passes over a mask bank of its own (seeded by ``[policy] seed``),
  as the daemon does. The recorded bank is not reproducible (its draw depends on every
  episode the daemon flew before), but both means estimate the same expectation from
  independent masks: per tick and axis the difference is ~N(0, 2σ²/T), so
  ``|replayed − recorded| ≤ 6 σ √(2/T)`` holds except with negligible probability (the
  report counts the ticks inside that bound; tests assert all are). Measured on the test
  session (T = 1000, 4 mask seeds): at most 3.6 of those σ√(2/T) units, RMS
  0.004–0.010 m/s forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aerolearn.core.types import EpisodeKind, Source
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import ACTION_NAMES
from aerolearn.learning.checkpoint import Checkpoint
from aerolearn.learning.ensemble import EnsembleEstimator
from aerolearn.learning.features import frame_offsets
from aerolearn.learning.uncertainty import MCDropoutEstimator

Arr = NDArray[np.float64]
MC_BOUND_SIGMAS = 6.0


@dataclass(frozen=True)
class Replay:
    """One episode replayed; arrays are per tick (N) or per tick and axis (N, 4)."""

    episode: int
    kind: EpisodeKind
    version: int
    mc_samples: int  # 0: dropout off
    recorded_versions: tuple[int, ...]  # policy versions live during the episode
    t_s: Arr
    source: NDArray[np.int8]
    command: Arr  # recorded executed action
    recorded_mean: Arr  # recorded policy mean (NaN where none was computed)
    recorded_std: Arr
    recorded_uncertainty: Arr
    action: Arr  # the replayed policy action
    std: Arr | None  # replayed MC std (None with dropout off)
    uncertainty: Arr | None
    members: int = 0  # an ensemble checkpoint's members (then mc_samples is 0)

    @property
    def mode(self) -> str:
        if self.members:
            return f"ensemble of {self.members} members"
        return f"MC dropout, {self.mc_samples} passes" if self.mc_samples else "dropout off"


def replay_columns(cols: SampleColumns, ckpt: Checkpoint, *, mc_samples: int = 0,
                   seed: int = 0, episode: int = -1,
                   kind: EpisodeKind = EpisodeKind.AUTONOMOUS) -> Replay:
    """Every tick's recorded state through ``ckpt``'s policy (rows with NaN states: NaN).
    An ensemble checkpoint replays as the daemon flies it: the members' mean and spread
    (``mc_samples`` is then not used); a pad-frame policy's mean plus the recorded pad
    velocity estimate."""
    x = cols.state.astype(np.float64)
    std = unc = None
    if ckpt.members or mc_samples:
        est: EnsembleEstimator | MCDropoutEstimator
        if ckpt.members:
            est = EnsembleEstimator(ckpt.ensemble, version=ckpt.version, pin=False,
                                    dtype=np.float64)
            mc_samples = 0
        else:
            est = MCDropoutEstimator(ckpt.model, version=ckpt.version, samples=mc_samples,
                                     masks="bank", seed=seed)
        batch = est.estimate_batch(x) if len(x) else None
        action = batch.mean if batch is not None else np.empty((0, 4))
        std = batch.std if batch is not None else np.empty((0, 4))
        unc = batch.uncertainty if batch is not None else np.empty(0)
    else:
        action = ckpt.model.predict(x) if len(x) else np.empty((0, 4))
    if ckpt.spec.pad_frame:  # as the daemon flew it: plus the pad velocity it estimated
        action = action + frame_offsets(ckpt.spec, cols.pad_vel_heading_est_mps)
    versions = tuple(sorted({int(v) for v in cols.policy_version.tolist() if v >= 0}))
    f64 = np.float64
    return Replay(episode, kind, ckpt.version, mc_samples, versions, cols.t_s.astype(f64),
                  cols.source.copy(), cols.action.astype(f64), cols.policy_mean.astype(f64),
                  cols.policy_std.astype(f64), cols.uncertainty.astype(f64), action, std, unc,
                  len(ckpt.members) + 1 if ckpt.members else 0)


def rms(a: Arr, b: Arr, rows: NDArray[np.bool_]) -> tuple[int, Arr]:
    """Rows compared (both finite on every axis) and the per-axis RMS of a − b over them."""
    ok = rows & np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    n = int(ok.sum())
    if not n:
        return 0, np.full(a.shape[1], math.nan)
    return n, np.sqrt(np.mean((a[ok] - b[ok]) ** 2, axis=0))


def rms_table(r: Replay) -> list[tuple[str, int, Arr]]:
    """(label, ticks, per-axis RMS): vs the command for each authority, then vs the mean."""
    rows = []
    for src in Source:
        mask = r.source == src
        if mask.any():
            n, v = rms(r.action, r.command, mask)
            rows.append((f"vs command, {src.name.lower()} ticks", n, v))
    everywhere = np.ones(len(r.t_s), dtype=bool)
    n, v = rms(r.action, r.recorded_mean, everywhere)
    rows.append(("vs recorded policy mean", n, v))
    return rows


def mc_bound(r: Replay) -> Arr | None:
    """Per tick and axis, the 6σ√(2/T) bound on |replayed − recorded mean| (MC mode)."""
    if not r.mc_samples:
        return None
    return MC_BOUND_SIGMAS * r.recorded_std * math.sqrt(2.0 / r.mc_samples)


def report(r: Replay) -> str:
    """The text the command prints."""
    versions = ", ".join(f"v{v}" for v in r.recorded_versions) or "none"
    lines = [f"episode {r.episode} ({r.kind.name.lower()}, {len(r.t_s)} ticks, "
             f"policy live: {versions}) replayed through v{r.version}, {r.mode}",
             f"{'RMS difference':34s}{'ticks':>7s}" + "".join(f"{a:>16s}" for a in ACTION_NAMES)]
    for label, n, v in rms_table(r):
        lines.append(f"{label:34s}{n:7d}" + "".join(f"{x:16.5f}" for x in v))
    bound = mc_bound(r)
    if bound is not None:
        diff = np.abs(r.action - r.recorded_mean)
        ok = np.isfinite(diff) & np.isfinite(bound)
        inside = int((diff[ok] <= bound[ok]).sum())
        lines.append(f"within 6σ√(2/T) of the recorded mean: {inside} of {int(ok.sum())} "
                     "tick-axes (MC error of two T-pass means)")
    lines.append(_uncertainty_line("recorded", r.recorded_uncertainty))
    if r.uncertainty is not None:
        lines.append(_uncertainty_line("replayed", r.uncertainty))
    return "\n".join(lines)


def _uncertainty_line(label: str, u: Arr) -> str:
    ok = u[np.isfinite(u)]
    if not len(ok):
        return f"uncertainty {label}: none (no policy output on any tick)"
    return (f"uncertainty {label} ((m/s)²): mean {ok.mean():.5f}, max {ok.max():.5f}, "
            f"final {ok[-1]:.5f} over {len(ok)} ticks")
