"""Read-only summary of a data directory, for ``aerolearn dataset info`` and the logs.

Kept apart from :mod:`aerolearn.data.dataset` (which writes and reads the episodes): this is only
a reader of what the writer left — ``meta/`` when it matches ``data/``, else each Parquet
file's own metadata — and it changes nothing. Every episode file is checked as the recorder
checks it on load (its sha256 against episodes.jsonl, or read whole where no hash is
listed); refused files and discarded journals are counted and named, never summarised as
healthy data.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from aerolearn.core.errors import JournalError
from aerolearn.core.types import EpisodeKind, Source
from aerolearn.data.dataset import (
    FORMAT_VERSION,
    EpisodeRecord,
    episode_files,
    read_episode,
    read_episode_record,
    read_episodes_jsonl,
    read_unflown,
)


@dataclass(frozen=True, slots=True)
class DatasetInfo:
    """What a data directory holds, for the CLI and the logs."""

    root: str
    format_version: int
    codebase_version: str
    state_dim: int
    fps: float
    episodes: int
    frames: int
    episodes_by_kind: tuple[int, ...]  # indexed by EpisodeKind value
    frames_by_source: tuple[int, ...]  # indexed by Source value
    human_frames_by_kind: tuple[int, ...]  # demonstration / intervention / baseline
    duration_s: float
    interrupted: int
    ended_with_outcome: int
    landed: int
    on_pad: int
    mean_r_m: float  # over landed episodes; NaN if none
    unrecovered_journals: int
    meta_consistent: bool  # episodes.jsonl matches the Parquet files
    unreadable: tuple[str, ...] = ()  # refused episode files: "name: reason" (not counted above)
    discarded_journals: tuple[str, ...] = ()  # journals set aside as *.corrupt (episodes lost)
    unflown: tuple[str, ...] = ()  # episodes that ended before their first tick: "index: why"

    def __str__(self) -> str:
        kinds = ", ".join(f"{k.name.lower()} {self.episodes_by_kind[k]}" for k in EpisodeKind)
        srcs = ", ".join(f"{s.name.lower()} {self.frames_by_source[s]:,}" for s in Source)
        h = self.human_frames_by_kind
        r = "n/a" if math.isnan(self.mean_r_m) else f"{self.mean_r_m:.3f} m"
        lines = [
            f"aerolearn dataset {self.root} (format {self.format_version}, "
            f"written by aerolearn {self.codebase_version})",
            f"  episodes: {self.episodes} ({kinds}); {self.interrupted} interrupted",
            f"  samples:  {self.frames:,} (state width {self.state_dim}, {self.fps:g} Hz), "
            f"{self.duration_s:.1f} s recorded",
            f"  by source: {srcs}",
            f"  human samples: demonstrations {h[EpisodeKind.DEMONSTRATION]:,}, "
            f"interventions {h[EpisodeKind.AUTONOMOUS]:,}",
            f"  outcomes: {self.ended_with_outcome} reported, {self.landed} landed, "
            f"{self.on_pad} on the pad, mean radial error {r}",
        ]
        if self.unflown:
            lines.append(f"  not flown: {len(self.unflown)} episodes ended before their first "
                         "tick (meta/unflown.jsonl):")
            lines += [f"    {u}" for u in self.unflown]
        if self.unrecovered_journals:
            lines.append(f"  unrecovered journals: {self.unrecovered_journals} "
                         "(recovered on the next start)")
        if self.unreadable:
            lines.append(f"  WARNING: {len(self.unreadable)} unreadable episode files, refused "
                         "(not in the figures above, not used for training):")
            lines += [f"    {u}" for u in self.unreadable]
        if self.discarded_journals:
            lines.append(f"  WARNING: {len(self.discarded_journals)} journals discarded "
                         "(no readable header; their episodes are lost): "
                         + ", ".join(self.discarded_journals))
        if not self.meta_consistent:
            lines.append("  meta/episodes.jsonl is out of date; summary read from data/")
        return "\n".join(lines)


def dataset_info(root: str | Path) -> DatasetInfo:
    """Summarise ``root`` without changing anything (reads data/ if meta/ is stale)."""
    root = Path(root)
    files = episode_files(root)
    listed, dropped = read_episodes_jsonl(root / "meta" / "episodes.jsonl")
    by_index = {r.episode_index: r for r in listed}
    consistent = dropped == 0 and set(by_index) == set(files)
    by_index, unreadable = _checked(files, by_index, consistent)
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
    except (OSError, ValueError):
        info = {}
    recs = [by_index[i] for i in sorted(by_index)]
    landed = [r.outcome for r in recs if r.outcome is not None and r.outcome.landed]
    human = [0] * len(EpisodeKind)
    for r in recs:
        human[r.kind] += r.source_counts[Source.HUMAN]
    state_dim = int(info.get("state_dim", 0))
    for path in [] if state_dim else [files[i] for i in by_index]:
        state_dim = pq.read_schema(path).field("observation.state").type.list_size
        break
    return DatasetInfo(
        root=str(root), format_version=int(info.get("format_version", FORMAT_VERSION)),
        codebase_version=str(info.get("codebase_version", "?")), state_dim=state_dim,
        fps=float(info.get("fps", math.nan)), episodes=len(recs),
        frames=sum(r.length for r in recs),
        episodes_by_kind=tuple(sum(r.kind == k for r in recs) for k in EpisodeKind),
        frames_by_source=tuple(sum(r.source_counts[s] for r in recs) for s in Source),
        human_frames_by_kind=tuple(human),
        duration_s=sum(r.t_end_s - r.t_start_s for r in recs if r.length > 1),
        interrupted=sum(r.interrupted for r in recs),
        ended_with_outcome=sum(r.outcome is not None for r in recs),
        landed=len(landed), on_pad=sum(o.on_pad for o in landed),
        mean_r_m=float(np.mean([o.r_m for o in landed])) if landed else math.nan,
        unrecovered_journals=len(list((root / "journal").glob("episode_*.journal"))),
        meta_consistent=consistent, unreadable=tuple(unreadable),
        discarded_journals=tuple(sorted(p.name for p in
                                        (root / "journal").glob("*.journal.corrupt"))),
        unflown=tuple(f"episode {r.episode_index}: {r.outcome.reason if r.outcome else '?'}"
                      for r in read_unflown(root)),
    )


def _checked(files: dict[int, Path], listed: dict[int, EpisodeRecord],
             consistent: bool) -> tuple[dict[int, EpisodeRecord], list[str]]:
    """The records of the files that pass the recorder's load checks, and the refusals."""
    good: dict[int, EpisodeRecord] = {}
    refused: list[str] = []
    for i, path in files.items():
        line = listed.get(i)
        try:
            if line is not None and line.sha256:
                if hashlib.sha256(path.read_bytes()).hexdigest() != line.sha256:
                    raise JournalError(f"{path.name}: checksum mismatch with episodes.jsonl")
            else:
                read_episode(path)
            good[i] = line if consistent and line is not None else read_episode_record(path)
        except (JournalError, OSError) as exc:
            refused.append(str(exc).replace(str(path), path.name))
    return good, refused
