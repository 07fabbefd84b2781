"""``aerolearn replay``'s command body: load the episode and the policy (one-line refusals
naming the flag), replay (:mod:`aerolearn.experiments.replay`), print, plot."""

from __future__ import annotations

from pathlib import Path

from aerolearn.core.errors import AerolearnError, CheckpointError, JournalError
from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import episode_files, listed_hashes, read_episode, read_episode_record
from aerolearn.experiments.replay import replay_columns, report
from aerolearn.learning.checkpoint import Checkpoint, PolicyStore


def load_episode(dataset: Path, episode: int) -> tuple[SampleColumns, EpisodeKind]:
    """An episode's columns (checked against episodes.jsonl) and kind; one-line refusals."""
    if not (dataset / "data").is_dir():
        raise AerolearnError(f"--data-dir: {dataset} is not a dataset folder (no data/ inside)")
    files = episode_files(dataset)
    if episode not in files:
        have = f"{min(files)}..{max(files)}" if files else "none"
        raise AerolearnError(f"EPISODE {episode} is not in {dataset} (episodes: {have}; "
                             "see `aerolearn dataset info`)")
    try:
        cols = read_episode(files[episode], listed_hashes(dataset).get(episode, ""))
        return cols, read_episode_record(files[episode]).kind
    except JournalError as exc:
        raise AerolearnError(str(exc)) from None


def load_policy(root: Path, cfg: AppConfig, version: int | None, recorded: tuple[int, ...]
                ) -> Checkpoint:
    """``version``, else the newest version live in the episode, else the newest good one."""
    if not root.is_dir():
        raise AerolearnError(f"--policy: no policy store at {root}")
    store = PolicyStore(root, cfg.policy, cfg.features)
    if not store.versions():
        raise AerolearnError(f"--policy: no policy in {root}")
    want = version if version is not None else (recorded[-1] if recorded else None)
    if want is None:
        scan = store.latest_good()
        if scan.checkpoint is None:
            raise AerolearnError(f"--policy: no usable policy in {store.root}")
        return scan.checkpoint
    if want not in store.versions():
        have = ", ".join(f"v{v}" for v in store.versions())
        flag = "--version" if version is not None else "the episode's policy"
        raise AerolearnError(f"{flag} v{want} is not in {store.root} (stored: {have})")
    try:
        return store.load(want)
    except CheckpointError as exc:
        raise AerolearnError(f"--policy: {exc}") from None


def cmd_replay(episode: int, data_dir: str | None, config: str, policy: str | None,
               version: int | None, mc_samples: int, plot: str | None) -> int:
    """``aerolearn replay``: print the report (and draw ``plot``); exit status 0."""
    if mc_samples == 1:
        raise AerolearnError("--mc-samples must be 0 (dropout off) or at least 2, got 1")
    if plot and not Path(plot).resolve().parent.is_dir():
        raise AerolearnError(f"--plot {plot}: its folder does not exist")
    cfg = load_settings(config, key="--config")
    root = Path(data_dir if data_dir is not None else cfg.run.data_dir)
    cols, kind = load_episode(root / "dataset", episode)
    if cols.state_dim != cfg.features.n_inputs:
        raise AerolearnError(f"EPISODE {episode} has states of width {cols.state_dim}; "
                             f"--config's [features] give {cfg.features.n_inputs}")
    recorded = tuple(sorted({int(v) for v in cols.policy_version.tolist() if v >= 0}))
    ckpt = load_policy(Path(policy) if policy else root / "policies", cfg, version, recorded)
    r = replay_columns(cols, ckpt, mc_samples=mc_samples, seed=cfg.policy.seed,
                       episode=episode, kind=kind)
    print(report(r))
    if plot:
        from aerolearn.experiments.replay_plot import plot_replay

        print(f"wrote {plot_replay(r, Path(plot))}")
    return 0
