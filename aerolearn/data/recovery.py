"""Crash recovery of a data directory, run by :meth:`aerolearn.data.recorder.Recorder.open`.

Every Parquet episode is checked (its sha256 against episodes.jsonl) and goes back into the
replay buffer; every leftover journal becomes a Parquet episode (flagged ``interrupted``
unless its end record made it to disk); what cannot be used is set aside, never deleted
with data in it, and listed in the :class:`RecoveryReport`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from aerolearn.core.errors import JournalError
from aerolearn.core.types import EpisodeKind, Sample
from aerolearn.data.buffer import ReplayBuffer, SampleColumns
from aerolearn.data.dataset import (
    DatasetWriter,
    EpisodeMeta,
    EpisodeRecord,
    build_record,
    episode_files,
    file_sha256,
    meta_from_json,
    outcome_from_json,
    read_episode,
    read_episode_record,
    read_episodes_jsonl,
)
from aerolearn.data.journal_format import read_journal


@dataclass(frozen=True, slots=True)
class RecoveryReport:
    """What :meth:`Recorder.open` found and did."""

    episodes_loaded: int
    samples_loaded: int  # including the recovered ones
    journals_recovered: tuple[int, ...]  # episode indices rebuilt from journals
    samples_recovered: int
    journals_discarded: tuple[str, ...]  # already in data/, empty, or unreadable (set aside)
    journals_lost: tuple[str, ...]  # discarded with data in them (set aside as .corrupt)
    meta_rebuilt: bool
    errors: tuple[str, ...]  # files left untouched because they could not be read or written

    def __str__(self) -> str:
        s = (f"recovered {self.episodes_loaded} episodes, {self.samples_loaded} samples; "
             f"{len(self.journals_recovered)} journals -> {self.samples_recovered} samples")
        if self.journals_lost:
            s += f"; {len(self.journals_lost)} journals discarded: " + "; ".join(
                self.journals_lost)
        if self.errors:
            s += f"; {len(self.errors)} problems: " + "; ".join(self.errors)
        return s


class Recovery:
    """Brings a data directory back to a consistent state and fills the buffer."""

    def __init__(self, root: Path, dataset: DatasetWriter, buffer: ReplayBuffer) -> None:
        self.root, self.dataset, self.buffer = root, dataset, buffer
        self.state_dim = buffer.state_dim
        self.parts: list[SampleColumns] = []
        self.seen: set[int] = set()
        self.seen_files: set[int] = set()
        self.recovered: list[int] = []
        self.samples_recovered = 0
        self.discarded: list[str] = []
        self.lost: list[str] = []
        self.errors: list[str] = []
        self.next_index = 0  # first free episode index (after run())
        self.next_global = 0  # first free global frame ``index``

    def run(self) -> RecoveryReport:
        self._check_info()
        for sub in ("data", "meta"):
            for tmp in (self.root / sub).glob(".*.tmp"):
                tmp.unlink()  # an incomplete atomic write, never a finished file
        listed, dropped = read_episodes_jsonl(self.root / "meta" / "episodes.jsonl")
        self._load_parquet({r.episode_index: r for r in listed})
        records = self.dataset.records
        on_disk = {i: r.to_json() for i, r in {**self.dataset.refused, **records}.items()}
        stale = dropped > 0 or {r.episode_index: r.to_json() for r in listed} != on_disk
        self._recover_journals()
        if stale or self.recovered:
            try:
                self.dataset.write_meta()
            except OSError as exc:
                self.errors.append(f"meta/: {exc}")
        self.parts.sort(key=lambda c: int(c.episode_index[0]))
        for part in self.parts:
            self.buffer.load_episodes(part)
        self.next_index = max([*self.seen, *_deleted_indices(self.root)], default=-1) + 1
        ends = [r.dataset_from_index + r.length for r in records.values()]
        self.next_global = max([len(self.buffer), *ends])
        return RecoveryReport(len(records), len(self.buffer), tuple(self.recovered),
                              self.samples_recovered, tuple(self.discarded), tuple(self.lost),
                              stale, tuple(self.errors))

    def _check_info(self) -> None:
        try:
            info = json.loads((self.root / "meta" / "info.json").read_text())
            width = int(info["state_dim"])
        except (OSError, ValueError, KeyError, TypeError):
            return  # absent or torn: rewritten from data/
        if width != self.state_dim:
            raise JournalError(f"{self.root} holds samples of state width {width}, configured "
                               f"{self.state_dim}; use another data directory")

    def _load_parquet(self, listed: dict[int, EpisodeRecord]) -> None:
        """Every Parquet file, checked against its episodes.jsonl sha256 where listed."""
        files = episode_files(self.root)
        self.seen_files = set(files)
        for index, path in files.items():
            self.seen.add(index)
            line = listed.get(index)
            want = line.sha256 if line is not None else ""
            try:
                cols = read_episode(path, want)
                record = read_episode_record(path)
                sha = want or file_sha256(path)
            except (JournalError, OSError) as exc:
                self.errors.append(f"{exc} (not used)")
                if line is not None:
                    self.dataset.refused[index] = line
                continue
            if cols.state_dim != self.state_dim or record.episode_index != index:
                self.errors.append(f"{path}: state width {cols.state_dim} or index mismatch")
                continue
            if len(cols):
                self.parts.append(cols)
                self.dataset.records[index] = dataclasses.replace(record, sha256=sha)
            else:  # a 0-row file of an older aerolearn: an episode without ticks has none
                path.unlink()
                self.discarded.append(f"{path.name} (no ticks, removed)")

    def _recover_journals(self) -> None:
        for path in sorted((self.root / "journal").glob("episode_*.journal")):
            stem = path.stem.removeprefix("episode_")
            if not stem.isdigit():
                continue
            index = int(stem)
            self.seen.add(index)
            if index in self.dataset.records:
                path.unlink()  # its Parquet file is already durable
                self.discarded.append(f"{path.name} (already in data/)")
                continue
            if index in self.seen_files:  # an unreadable Parquet file: touch neither
                self.errors.append(f"{path}: kept, its Parquet file is unreadable")
                continue
            try:
                self._recover_one(index, path)
            except (JournalError, OSError) as exc:
                self.errors.append(f"{path}: {exc}")

    def _recover_one(self, index: int, path: Path) -> None:
        j = read_journal(path)
        if j.episode_index is None:
            note = f"{path.name} (no readable header, {j.file_bytes} bytes)"
            if j.file_bytes:
                path.rename(path.with_suffix(".journal.corrupt"))
                self.lost.append(f"{note}, set aside as {path.name}.corrupt")
            else:
                path.unlink()
            self.discarded.append(note)
            return
        if j.state_dim != self.state_dim or j.episode_index != index:
            raise JournalError(f"state width {j.state_dim} / episode {j.episode_index} "
                               "does not match; left untouched")
        cols = SampleColumns.from_samples(j.samples, self.state_dim)
        kind, meta = _header_meta(j.meta_json, j.samples)
        outcome = None
        if j.end_json is not None:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                outcome = outcome_from_json(json.loads(j.end_json)["outcome"])
        before = sum(r.length for i, r in self.dataset.records.items() if i < index)
        record = build_record(cols, index, kind, meta, outcome,
                              interrupted=j.end_json is None, dataset_from_index=before)
        if not len(cols):  # begun, no tick reached the disk: nothing to keep
            path.unlink()
            self.discarded.append(f"{path.name} (no ticks)")
            return
        self.parts.append(cols)  # in the buffer even if writing it fails below
        self.dataset.write_episode(cols, record)  # OSError: journal kept for next time
        path.unlink()
        self.recovered.append(index)
        self.samples_recovered += len(cols)


def _deleted_indices(root: Path) -> list[int]:
    """Indices of the episodes moved to deleted/ (discarded, `dataset delete`): never
    given to a new episode, so an index names one flight for good."""
    out = []
    for p in (root / "deleted").glob("episode_*.parquet"):
        stem = p.name.removeprefix("episode_").split(".")[0]
        if stem.isdigit():
            out.append(int(stem))
    return out


def _header_meta(raw: bytes, samples: tuple[Sample, ...]) -> tuple[EpisodeKind, EpisodeMeta]:
    try:
        d = json.loads(raw)
        return EpisodeKind[d["kind"]], meta_from_json(d)
    except (ValueError, KeyError, TypeError):
        kind = samples[0].kind if samples else EpisodeKind.DEMONSTRATION
        return kind, EpisodeMeta()
