"""Data for ``aerolearn experiment uncertainty``: rollouts with scored ticks, predictors.

On a finished session (``aerolearn run --data-dir D``) the demo-trained policy (v1) and the
R.A.I. policy (the newest version) each fly N seeded starts on the batched SITL
(:mod:`aerolearn.experiments.evaluate`), unsupervised. Every ``every``-th tick is *scored*:
the state, the policy's action and the simulated demonstrator's action at that state are
kept. Each predictor then scores those states:

* ``mc_bank`` — the daemon's MC dropout (T passes, one mask bank per episode, refreshed
  between episodes as :meth:`PolicyRuntime.refresh_masks` does);
* ``mc_fresh`` — MC dropout with fresh masks for every estimate (the paper's procedure);
* ``ensemble`` — the spread of K members (same architecture, data and recipe: v1's
  training on the demonstrations, then each later version's fine-tuning on the same samples
  with the same epochs, via :func:`aerolearn.learning.training.fit`, other seeds);
* ``distance`` — distance to the nearest training state of that policy, in its
  normaliser's standardised input units (a baseline that knows nothing of the network);
* ``speed`` — the commanded speed ‖(forward, right, down)‖ (the trivial baseline).

Uncertainty is the sum of the forward/right/down variances, as in the daemon.

Choices (stated in the report): the rollouts fly the deterministic forward pass (dropout
off), as ``aerolearn evaluate`` does, not the daemon's MC mean (they differ by the MC error,
~3 % of σ); the demonstrator's action is :func:`sitl.pilot.pilot.landing_command` on the
*true* state (no perception delay, noise or hand lag), its phase tracked along the rollout
and its heading reference the start heading; the pad is static (the demonstrator's pad
velocity feed-forward is then zero). Cue thresholds come from v1's scores on the
demonstration states (≤ 1500, as the daemon's ``calibrate_cues``; for ``distance``
leave-one-demonstration-out) and are kept for the R.A.I. policy, as the daemon does with
``[cue_levels] recalibrate = "never"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from aerolearn.core.types import EpisodeKind, Source, StartPose
from aerolearn.daemon.envelope import EnvelopeConfig
from aerolearn.daemon.settings import AppConfig
from aerolearn.data.buffer import ReplayBuffer
from aerolearn.experiments.evaluate import (
    SUCCESS_RADIUS_M,
    BatchedFleet,
    Observations,
    command_offsets,
    enveloped,
    policy_inputs,
)
from aerolearn.learning.checkpoint import Checkpoint, PolicyStore
from aerolearn.learning.ensemble import EnsembleEstimator
from aerolearn.learning.policy import Model
from aerolearn.learning.trainer import MEMBER_SEED_STRIDE
from aerolearn.learning.training import fit
from aerolearn.learning.uncertainty import UNCERTAINTY_AXES, MCDropoutEstimator
from sitl.pilot.config import Phase, PilotConfig, PilotView
from sitl.pilot.pilot import landing_command, to_heading
from sitl.sim import PadConfig, SimConfig

Arr = NDArray[np.float64]
AXES = list(UNCERTAINTY_AXES)
CAL_MAX_STATES = 1500  # the daemon's PolicyRuntime.uncertainties subsample


@dataclass(frozen=True)
class Session:
    """What a session left: the policy versions in order and its human samples."""

    versions: tuple[Checkpoint, ...]  # v1 … newest
    demo_x: Arr
    demo_episode: NDArray[np.int64]
    human_x: Arr  # every human sample, in recording order (demonstrations first)
    human_y: Arr


def human_samples(buffer: ReplayBuffer, pad_frame: bool = False
                  ) -> tuple[Arr, Arr, NDArray[np.int64], NDArray[np.bool_]]:
    """(X, Y, episode index, is-demonstration) of every finite human sample, in order
    (``pad_frame``: Y relative to the pad's motion, as the trainer regresses it)."""
    xs, ys, eps, demo = [], [], [], []
    for span in buffer.episodes():
        c = buffer.episode_arrays(span.episode_index)
        y = c.human_targets(pad_frame).astype(np.float64)
        m = (c.source == Source.HUMAN) & np.isfinite(c.state).all(1) & np.isfinite(y).all(1)
        xs.append(c.state[m].astype(np.float64))
        ys.append(y[m])
        eps.append(np.full(int(m.sum()), span.episode_index, np.int64))
        demo.append(np.full(int(m.sum()), span.kind == EpisodeKind.DEMONSTRATION))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(eps), np.concatenate(demo)


def load_session(data_dir: Path, cfg: AppConfig) -> Session:
    """The dataset and every loadable policy version of ``data_dir``."""
    from aerolearn.core.errors import AerolearnError
    from aerolearn.data.dataset import load_dataset

    store = PolicyStore(data_dir / "policies", cfg.policy, cfg.features)
    versions = tuple(store.load(v) for v in store.versions())
    if not versions:
        raise AerolearnError(f"{data_dir}/policies: no policy versions")
    buffer = ReplayBuffer(cfg.features.n_inputs)
    for cols in load_dataset(data_dir / "dataset"):
        if cols.state_dim != cfg.features.n_inputs:
            raise AerolearnError(f"{data_dir}/dataset: states of width {cols.state_dim}, "
                                 f"[features] gives {cfg.features.n_inputs}")
        buffer.load_episodes(cols)
    x, y, ep, demo = human_samples(buffer, cfg.features.pad_frame)
    if demo.sum() < 2:
        raise AerolearnError(f"{data_dir}/dataset: no demonstration samples")
    return Session(versions, x[demo], ep[demo], x, y)


def training_rows(session: Session, ck: Checkpoint) -> int:
    """How many of the session's human samples (in order) version ``ck`` was trained on."""
    n = ck.data.n_samples
    return n if 0 < n <= len(session.human_x) else len(session.human_x)


# ---- rollouts ------------------------------------------------------------------------------

@dataclass
class Rollouts:
    """One policy's unsupervised episodes and its scored ticks."""

    bad: NDArray[np.bool_]  # per episode
    r_cm: Arr  # per episode (NaN: not landed)
    reason: list[str]
    episode: NDArray[np.int64] = field(default_factory=lambda: np.empty(0, np.int64))
    t_s: Arr = field(default_factory=lambda: np.empty(0))
    x: Arr = field(default_factory=lambda: np.empty((0, 3)))
    action: Arr = field(default_factory=lambda: np.empty((0, 4)))
    demo_action: Arr = field(default_factory=lambda: np.empty((0, 4)))

    @property
    def action_error(self) -> Arr:
        """‖policy − demonstrator‖ over forward/right/down, m/s."""
        return np.asarray(np.linalg.norm((self.action - self.demo_action)[:, AXES], axis=1))


def _view(obs: Observations, i: int) -> PilotView:
    """The demonstrator's noiseless, undelayed view of vehicle ``i`` (static pad)."""
    rel = obs.pad_rel_heading_m[i]
    yaw = float(obs.yaw_rad[i])
    vf, vr = to_heading(float(obs.vel_ned_mps[i, 0]), float(obs.vel_ned_mps[i, 1]), yaw)
    return PilotView(obs.t_s, float(rel[0]), float(rel[1]), float(rel[2]),
                     float(obs.altitude_m[i]), yaw, -vf, -vr, 0.0, 0.0)


def fly_scored(model: Model, ck: Checkpoint, cfg: SimConfig, starts: Sequence[StartPose], *,
               seed: int, envelope: EnvelopeConfig, pilot: PilotConfig, tick_hz: float,
               every: int) -> Rollouts:
    """Fly all starts at once (deterministic forward); keep every ``every``-th tick."""
    fleet = BatchedFleet(cfg, starts, seed, PadConfig(motion="static"))
    n, dt = fleet.n, 1.0 / tick_hz
    phases: list[Phase] = ["approach"] * n
    yaw_ref = fleet.observe().yaw_rad.copy()
    rows: dict[str, list[Arr]] = {"episode": [], "t": [], "x": [], "a": [], "d": []}
    tick = 0
    while not fleet.done.all() and tick < int(1e7):
        obs, active = fleet.observe(), ~fleet.done
        x = policy_inputs(obs, ck.spec)
        act = np.asarray(model.predict(x), dtype=np.float64) + command_offsets(obs, ck.spec)
        demo = np.zeros((n, 4))
        for i in map(int, np.flatnonzero(active)):
            cmd, phases[i] = landing_command(_view(obs, i), phases[i], float(yaw_ref[i]), pilot)
            demo[i] = cmd.as_tuple()
        if tick % every == 0:
            idx = np.flatnonzero(active)
            rows["episode"].append(idx.astype(np.float64))
            rows["t"].append(np.full(len(idx), obs.t_s))
            rows["x"].append(x[idx])
            rows["a"].append(act[idx])
            rows["d"].append(demo[idx])
        fleet.command(enveloped(act, obs, envelope))
        fleet.step(dt)
        tick += 1
    outs = fleet.outcomes()
    good = [o is not None and o.landed and o.on_pad and o.r_m <= SUCCESS_RADIUS_M for o in outs]
    r = [o.r_m * 100.0 if o is not None and o.landed else math.nan for o in outs]
    return Rollouts(~np.array(good), np.array(r), ["flying" if o is None else o.reason
                                                    for o in outs],
                    np.concatenate(rows["episode"]).astype(np.int64), np.concatenate(rows["t"]),
                    np.concatenate(rows["x"]), np.concatenate(rows["a"]),
                    np.concatenate(rows["d"]))


# ---- predictors ----------------------------------------------------------------------------

Scorer = Callable[[Arr, NDArray[np.int64]], Arr]  # states, episode ids -> score per state


def mc_scorer(model: Model, samples: int, masks: str, seed: int) -> Scorer:
    """MC-dropout uncertainty; with a bank, a fresh bank for every episode."""
    est = MCDropoutEstimator(model, samples=samples, masks=masks,  # type: ignore[arg-type]
                             seed=seed, pin=False)

    def score(x: Arr, episode: NDArray[np.int64]) -> Arr:
        out = np.empty(len(x))
        for e in np.unique(episode):
            m = episode == e
            if masks == "bank":
                est.refresh_masks()
            out[m] = est.estimate_batch(x[m]).uncertainty
        return out

    return score


def ensemble_scorer(members: Sequence[Model]) -> Scorer:
    """Sum over forward/right/down of the members' variance (ddof=1): the daemon's
    :class:`EnsembleEstimator` (``[policy] uncertainty = "ensemble"``), in float64."""
    est = EnsembleEstimator(members, pin=False, dtype=np.float64)

    def score(x: Arr, episode: NDArray[np.int64]) -> Arr:
        return np.asarray(est.estimate_batch(x).uncertainty)

    return score


def distance_scorer(train_x: Arr, model: Model, train_episode: NDArray[np.int64] | None = None,
                    ) -> Scorer:
    """Nearest-training-state distance in standardised inputs; with ``train_episode`` the
    scored states are training states themselves and their own episode is left out."""
    std = np.asarray(model.normaliser.in_std)
    z = train_x / std

    def score(x: Arr, episode: NDArray[np.int64]) -> Arr:
        q = x / std
        if train_episode is None:
            return np.asarray(cKDTree(z).query(q)[0])
        out = np.empty(len(x))
        for e in np.unique(episode):
            m, keep = episode == e, train_episode != e
            out[m] = cKDTree(z[keep]).query(q[m])[0]
        return out

    return score


def speed_scorer(model: Model) -> Scorer:
    def score(x: Arr, episode: NDArray[np.int64]) -> Arr:
        return np.asarray(np.linalg.norm(model.predict(x)[:, AXES], axis=1))

    return score


def train_ensemble(session: Session, upto: Checkpoint, cfg: AppConfig, *, members: int,
                   seed: int, epochs: int | None = None) -> list[Model]:
    """K members through the session's training history up to ``upto`` (see module doc)."""
    tr = cfg.trainer
    history = [ck for ck in session.versions if ck.version <= upto.version]
    out = []
    for k in range(members):
        model: Model | None = None
        for j, ck in enumerate(history):
            n = training_rows(session, ck)
            res = fit(model, session.human_x[:n], session.human_y[:n], config=cfg.policy,
                      epochs=epochs or ck.metrics.epochs or 1,
                      batch_size=tr.batch_size, lr=tr.lr,
                      seed=seed + 7919 * j + MEMBER_SEED_STRIDE * k,
                      val_fraction=tr.val_fraction, weight_decay=tr.weight_decay,
                      refit_normaliser=tr.refit_normaliser, out_std_floor=tr.out_std_floor)
            if res.finite:
                model = res.model
        if model is None:
            raise RuntimeError(f"ensemble member {k}: training never produced finite weights")
        out.append(model)
    return out

