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
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from aerolearn.core.errors import JournalError
from aerolearn.core.types import EnvelopeClamp, EpisodeKind, HoldReason, Source
from aerolearn.data.dataset import (
    FORMAT_VERSION,
    EpisodeRecord,
    episode_files,
    read_episode,
    read_episode_record,
    read_episodes_jsonl,
    read_unflown,
)
from aerolearn.data.why import AgeStats, WhySummary, reasons_text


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
    records: tuple[EpisodeRecord, ...] = ()  # the healthy episodes, in index order

    @property
    def why_total(self) -> WhySummary:
        """The why figures of every episode that recorded them, pooled."""
        return pool_why([r.why for r in self.records if r.why is not None])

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
        lines += why_lines(self.records)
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
        records=tuple(recs),
    )


def pool_why(parts: list[WhySummary]) -> WhySummary:
    """Several episodes' why figures as one (counts summed, ages pooled)."""
    reasons: dict[HoldReason, int] = {}
    clamps: dict[EnvelopeClamp, int] = {}
    for w in parts:
        for r, n in w.hold_reasons.items():
            reasons[r] = reasons.get(r, 0) + n
        for b, n in w.clamps.items():
            clamps[b] = clamps.get(b, 0) + n
    return WhySummary(
        recorded=bool(parts) and all(w.recorded for w in parts), hold_reasons=reasons,
        clamped_ticks=sum(w.clamped_ticks for w in parts), clamps=clamps,
        deadline_misses=sum(w.deadline_misses for w in parts),
        telemetry_age=AgeStats.pooled([w.telemetry_age for w in parts]),
        pad_obs_age=AgeStats.pooled([w.pad_obs_age for w in parts]),
        gamepad_disconnected_ticks=sum(w.gamepad_disconnected_ticks for w in parts),
        trigger_ticks=sum(w.trigger_ticks for w in parts),
        takeovers=tuple(t for w in parts for t in w.takeovers))


def _clamps_text(w: WhySummary) -> str:
    parts = ", ".join(f"{str(b.name).lower()} {n}" for b, n in sorted(w.clamps.items()))
    return f"{w.clamped_ticks} ticks" + (f" ({parts})" if parts else "")


def _ms(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{round(1000 * x, 1) + 0.0:.1f}"  # no "-0.0"


def _age_text(a: AgeStats) -> str:
    none = f", {a.missing} ticks with none yet" if a.missing else ""
    return f"{_ms(a.mean_s)}/{_ms(a.max_s)} ms{none}"


def wall_text(unix_s: float) -> str:
    """A unix time as ``2026-12-15 18:03:12 UTC`` (``unknown`` if not recorded)."""
    if not math.isfinite(unix_s):
        return "unknown"
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(unix_s))


def episode_why_line(r: EpisodeRecord) -> str:
    """One episode's why figures (``aerolearn dataset info``)."""
    c = r.source_counts
    head = (f"    ep {r.episode_index:4d} {r.kind.name.lower():13s} started "
            f"{wall_text(r.meta.wall_start_unix_s)}, {r.length} ticks (human {c[Source.HUMAN]}, "
            f"policy {c[Source.POLICY]}, baseline {c[Source.BASELINE]}, "
            f"hold {c[Source.FAILSAFE]})")
    w = r.why
    if w is None or not w.recorded:
        return f"{head}: why not recorded (written before format 2)"
    return (f"{head}: holds {reasons_text(w.hold_reasons)}; clamps {_clamps_text(w)}; "
            f"deadline misses {w.deadline_misses}; telemetry age {_age_text(w.telemetry_age)}, "
            f"pad age {_age_text(w.pad_obs_age)} (mean/max){_takeover_text(w)}")


def _takeover_text(w: WhySummary) -> str:
    """``; takeovers 2 (cued 1: t=3.2 s 3 LEDs + buzzer; t=8.0 s no cue)`` or ""."""
    if not w.takeovers:
        return ""
    each = "; ".join(
        f"t={t:.1f} s " + (f"{leds} LED{'s' if leds != 1 else ''}" if leds else "")
        + (" + buzzer" if buzz and leds else "buzzer" if buzz else "")
        + ("" if leds or buzz else "no cue")
        for t, leds, buzz in w.takeovers)
    return f"; takeovers {len(w.takeovers)} (cued {w.cued_takeovers}: {each})"


def why_lines(records: tuple[EpisodeRecord, ...]) -> list[str]:
    """The why section: totals, then one line per episode."""
    if not records:
        return []
    known = [r.why for r in records if r.why is not None and r.why.recorded]
    old = len(records) - len(known)
    t = pool_why(known)
    lines = [f"  hold reasons: {reasons_text(t.hold_reasons)} ({t.hold_ticks} ticks)"]
    lines.append(f"  envelope clamps: {_clamps_text(t)}; inference deadline misses: "
                 f"{t.deadline_misses}")
    if t.takeovers:
        lines.append(f"  takeovers: {len(t.takeovers)}, {t.cued_takeovers} with a cue on "
                     "(LEDs or buzzer at the tick before)")
    lines.append(f"  telemetry age: {_age_text(t.telemetry_age)}; pad estimate age: "
                 f"{_age_text(t.pad_obs_age)} (mean/max over the ticks that had it)")
    if old:
        lines.append(f"  {old} episodes written before format 2: why not recorded "
                     "(not in the three lines above)")
    lines.append("  per episode:")
    return lines + [episode_why_line(r) for r in records]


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
