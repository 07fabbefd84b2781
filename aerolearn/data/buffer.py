"""In-memory replay buffer D: every recorded tick, stored column by column in numpy.

Storage grows in fixed-size chunks (``chunk_rows`` rows per column), so an append never
copies what is already stored: amortised and worst-case O(1), and no Python object is kept
per sample. Episodes are contiguous row ranges (one episode is recorded at a time).

Thread model: one owner, the daemon's event loop, appends and reads; nothing here locks.
The background trainer never sees the storage itself: :meth:`ReplayBuffer.training_arrays`
returns freshly allocated copies, which the trainer may use from an executor thread or a
child process while the loop keeps appending. The trainer polls :attr:`generation` (it
changes on every human sample) to decide whether there is anything new to learn from.

Stored precision: vectors and the uncertainty are float32 (what the policy trains on and
what the journal and the Parquet files hold, so all three copies are bit-identical);
timestamps are float64 (wall-clock seconds need it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from aerolearn.core.types import EpisodeKind, HoldReason, Sample, Source

CHUNK_ROWS = 4096
ACTION_DIM = 4
TRUTH_DIM = 3
PAD_VEL_DIM = 2

# field name -> (dtype, width); width 0 = scalar column, -1 = state width.
_SPECS: dict[str, tuple[type, int]] = {
    "t_s": (np.float64, 0),
    "episode_index": (np.int64, 0),
    "frame_index": (np.int64, 0),
    "kind": (np.int8, 0),
    "source": (np.int8, 0),
    "state": (np.float32, -1),
    "action": (np.float32, ACTION_DIM),
    "human_action": (np.float32, ACTION_DIM),
    "policy_mean": (np.float32, ACTION_DIM),
    "policy_std": (np.float32, ACTION_DIM),
    "uncertainty": (np.float32, 0),
    "cue_leds": (np.uint8, 0),
    "cue_buzzer": (np.bool_, 0),
    "policy_version": (np.int32, 0),
    "truth_vehicle_pos_ned_m": (np.float32, TRUTH_DIM),
    "truth_pad_pos_ned_m": (np.float32, TRUTH_DIM),
    "hold_reason": (np.int8, 0),
    "envelope_clamp_mask": (np.uint8, 0),
    "deadline_missed": (np.bool_, 0),
    "telemetry_age_s": (np.float32, 0),
    "pad_obs_age_s": (np.float32, 0),
    "gamepad_connected": (np.bool_, 0),
    "gamepad_trigger": (np.bool_, 0),
    "gamepad_age_s": (np.float32, 0),
    "authority": (np.int8, 0),
    "pad_vel_heading_est_mps": (np.float32, PAD_VEL_DIM),
}
WHY_FIELDS = ("hold_reason", "envelope_clamp_mask", "deadline_missed", "telemetry_age_s",
              "pad_obs_age_s", "gamepad_connected", "gamepad_trigger", "gamepad_age_s",
              "authority")
"""The per-tick "why" fields (dataset format 2); absent from older files."""


@dataclass(frozen=True, slots=True)
class SampleColumns:
    """A run of samples as one numpy array per :class:`~aerolearn.core.types.Sample` field.

    Field names and meaning are those of ``Sample``; ``kind`` and ``source`` hold the enum
    values. Row ``i`` of every array is sample ``i``.
    """

    t_s: np.ndarray
    episode_index: np.ndarray
    frame_index: np.ndarray
    kind: np.ndarray
    source: np.ndarray
    state: np.ndarray
    action: np.ndarray
    human_action: np.ndarray
    policy_mean: np.ndarray
    policy_std: np.ndarray
    uncertainty: np.ndarray
    cue_leds: np.ndarray
    cue_buzzer: np.ndarray
    policy_version: np.ndarray
    truth_vehicle_pos_ned_m: np.ndarray
    truth_pad_pos_ned_m: np.ndarray
    hold_reason: np.ndarray
    envelope_clamp_mask: np.ndarray
    deadline_missed: np.ndarray
    telemetry_age_s: np.ndarray
    pad_obs_age_s: np.ndarray
    gamepad_connected: np.ndarray
    gamepad_trigger: np.ndarray
    gamepad_age_s: np.ndarray
    authority: np.ndarray
    pad_vel_heading_est_mps: np.ndarray

    @staticmethod
    def empty(n: int, state_dim: int) -> SampleColumns:
        """Uninitialised columns for ``n`` samples of ``state_dim`` state values."""
        arrays: dict[str, np.ndarray] = {}
        for name, (dtype, width) in _SPECS.items():
            w = state_dim if width == -1 else width
            arrays[name] = np.empty((n, w) if w else (n,), dtype=dtype)
        return SampleColumns(**arrays)

    @staticmethod
    def from_samples(samples: Sequence[Sample], state_dim: int) -> SampleColumns:
        """Columns holding ``samples`` (cast to the stored dtypes)."""
        cols = SampleColumns.empty(len(samples), state_dim)
        for i, s in enumerate(samples):
            cols.write_row(i, s)
        return cols

    @staticmethod
    def concat(parts: Sequence[SampleColumns], state_dim: int) -> SampleColumns:
        """All rows of ``parts``, in order, in new arrays."""
        if not parts:
            return SampleColumns.empty(0, state_dim)
        return SampleColumns(
            **{f: np.concatenate([getattr(p, f) for p in parts]) for f in _SPECS}
        )

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def state_dim(self) -> int:
        return int(self.state.shape[1])

    def human_targets(self, pad_frame: bool = False) -> np.ndarray:
        """What the trainer regresses on: the human action, or with ``pad_frame`` (``[features]
        command_frame = "pad"``) its forward and right minus the recorded pad velocity
        estimate (NaN where there was none); a new array."""
        y = np.array(self.human_action)
        if pad_frame:
            with np.errstate(invalid="ignore"):  # NaN estimates, unfilled chunk rows: cut later
                y[:, :PAD_VEL_DIM] -= self.pad_vel_heading_est_mps
        return y

    def take(self, rows: slice | np.ndarray) -> SampleColumns:
        """The selected rows (slice, index array or boolean mask), as copies."""
        return SampleColumns(**{f: np.array(getattr(self, f)[rows]) for f in _SPECS})

    def write_row(self, i: int, s: Sample) -> None:
        """Store ``s`` in row ``i`` (floats beyond float32 range become ±inf)."""
        if len(s.state) != self.state.shape[1]:
            width = self.state.shape[1]
            raise ValueError(f"state has {len(s.state)} values, buffer expects {width}")
        with np.errstate(over="ignore"):
            self.t_s[i] = s.t_s
            self.episode_index[i] = s.episode_index
            self.frame_index[i] = s.frame_index
            self.kind[i] = s.kind
            self.source[i] = s.source
            self.state[i] = s.state
            self.action[i] = s.action
            self.human_action[i] = s.human_action
            self.policy_mean[i] = s.policy_mean
            self.policy_std[i] = s.policy_std
            self.uncertainty[i] = s.uncertainty
            self.cue_leds[i] = s.cue_leds
            self.cue_buzzer[i] = s.cue_buzzer
            self.policy_version[i] = s.policy_version
            self.truth_vehicle_pos_ned_m[i] = s.truth_vehicle_pos_ned_m
            self.truth_pad_pos_ned_m[i] = s.truth_pad_pos_ned_m
            self.hold_reason[i] = s.hold_reason
            self.envelope_clamp_mask[i] = s.envelope_clamp_mask
            self.deadline_missed[i] = s.deadline_missed
            self.telemetry_age_s[i] = s.telemetry_age_s
            self.pad_obs_age_s[i] = s.pad_obs_age_s
            self.gamepad_connected[i] = s.gamepad_connected
            self.gamepad_trigger[i] = s.gamepad_trigger
            self.gamepad_age_s[i] = s.gamepad_age_s
            self.authority[i] = s.authority
            self.pad_vel_heading_est_mps[i] = s.pad_vel_heading_est_mps

    def copy_rows_into(self, dst: SampleColumns, src_rows: slice, dst_start: int) -> None:
        """Copy ``self[src_rows]`` into ``dst`` starting at row ``dst_start``."""
        for f in _SPECS:
            block = getattr(self, f)[src_rows]
            getattr(dst, f)[dst_start : dst_start + block.shape[0]] = block

    def to_samples(self) -> list[Sample]:
        """The rows as :class:`Sample` objects (float32 values widened back to float)."""
        c = {f: getattr(self, f).tolist() for f in _SPECS}
        out = []
        for i in range(len(self)):
            out.append(
                Sample(
                    t_s=c["t_s"][i],
                    episode_index=c["episode_index"][i],
                    frame_index=c["frame_index"][i],
                    kind=EpisodeKind(c["kind"][i]),
                    source=Source(c["source"][i]),
                    state=tuple(c["state"][i]),
                    action=tuple(c["action"][i]),
                    human_action=tuple(c["human_action"][i]),
                    policy_mean=tuple(c["policy_mean"][i]),
                    policy_std=tuple(c["policy_std"][i]),
                    uncertainty=c["uncertainty"][i],
                    cue_leds=c["cue_leds"][i],
                    cue_buzzer=c["cue_buzzer"][i],
                    policy_version=c["policy_version"][i],
                    truth_vehicle_pos_ned_m=tuple(c["truth_vehicle_pos_ned_m"][i]),
                    truth_pad_pos_ned_m=tuple(c["truth_pad_pos_ned_m"][i]),
                    hold_reason=HoldReason(c["hold_reason"][i]),
                    envelope_clamp_mask=c["envelope_clamp_mask"][i],
                    deadline_missed=c["deadline_missed"][i],
                    telemetry_age_s=c["telemetry_age_s"][i],
                    pad_obs_age_s=c["pad_obs_age_s"][i],
                    gamepad_connected=c["gamepad_connected"][i],
                    gamepad_trigger=c["gamepad_trigger"][i],
                    gamepad_age_s=c["gamepad_age_s"][i],
                    authority=c["authority"][i],
                    pad_vel_heading_est_mps=tuple(c["pad_vel_heading_est_mps"][i]),
                )
            )
        return out

    def equals(self, other: SampleColumns) -> bool:
        """Same shapes, dtypes and values in every column (NaN equal to NaN)."""
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if a.dtype != b.dtype or a.shape != b.shape:
                return False
            nan_ok = a.dtype.kind == "f"
            if not np.array_equal(a, b, equal_nan=nan_ok):
                return False
        return True


@dataclass(frozen=True, slots=True)
class EpisodeSpan:
    """Summary of one episode held in the buffer."""

    episode_index: int
    kind: EpisodeKind
    start_row: int
    length: int
    human_count: int
    t_start_s: float
    t_end_s: float


class _Span:
    """Mutable running summary of one episode (internal; published as EpisodeSpan)."""

    __slots__ = ("index", "kind", "start", "length", "human", "t0", "t1")

    def __init__(self, index: int, kind: int, start: int) -> None:
        self.index, self.kind, self.start = index, kind, start
        self.length = self.human = 0
        self.t0 = self.t1 = 0.0

    def frozen(self) -> EpisodeSpan:
        return EpisodeSpan(
            self.index, EpisodeKind(self.kind), self.start, self.length, self.human,
            self.t0, self.t1,
        )


class ReplayBuffer:
    """The dataset D in memory: append per tick, read as arrays for the trainer."""

    def __init__(self, state_dim: int, chunk_rows: int = CHUNK_ROWS) -> None:
        if state_dim < 1 or chunk_rows < 1:
            raise ValueError(f"state_dim, chunk_rows must be >= 1, got {state_dim}, {chunk_rows}")
        self._state_dim = state_dim
        self._chunk_rows = chunk_rows
        self._chunks: list[SampleColumns] = []
        self._n = 0
        self._human = 0
        self._generation = 0
        self._spans: dict[int, _Span] = {}
        self._last: _Span | None = None
        self._discarded: set[int] = set()  # episodes the operator took out of D

    @property
    def state_dim(self) -> int:
        return self._state_dim

    def __len__(self) -> int:
        return self._n

    @property
    def human_count(self) -> int:
        """Samples whose executed action came from the human."""
        return self._human

    @property
    def generation(self) -> int:
        """Changes whenever human samples are added (the trainer's "anything new?" check)."""
        return self._generation

    def append(self, sample: Sample) -> None:
        """Add one tick. Its episode must be the latest one or a new one (contiguous).

        Raises ValueError (and stores nothing) for a wrong state width, a non-contiguous
        episode or an integer field out of its range.
        """
        last = self._last
        if last is None or last.index != sample.episode_index:
            self._check_new(sample.episode_index)
        chunk, row = divmod(self._n, self._chunk_rows)
        if chunk == len(self._chunks):
            self._chunks.append(SampleColumns.empty(self._chunk_rows, self._state_dim))
        try:
            self._chunks[chunk].write_row(row, sample)
        except OverflowError as exc:
            raise ValueError(f"sample field out of range: {exc}") from None
        if last is None or last.index != sample.episode_index:
            last = _Span(sample.episode_index, int(sample.kind), self._n)
            self._spans[last.index] = self._last = last
        span = last
        self._n += 1
        if span.length == 0:
            span.t0 = sample.t_s
        span.t1 = sample.t_s
        span.length += 1
        if sample.source == Source.HUMAN:
            span.human += 1
            self._human += 1
            self._generation += 1

    def load_episodes(self, columns: SampleColumns) -> None:
        """Bulk-add whole episodes (e.g. read back from Parquet); each must be new here."""
        if columns.state_dim != self._state_dim:
            raise ValueError(f"state width {columns.state_dim}, buffer expects {self._state_dim}")
        n = len(columns)
        if n == 0:
            return
        ep = columns.episode_index
        bounds = [0, *(np.flatnonzero(ep[1:] != ep[:-1]) + 1).tolist(), n]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            self._load_one(columns, a, b)

    def _load_one(self, cols: SampleColumns, a: int, b: int) -> None:
        index = int(cols.episode_index[a])
        self._check_new(index)
        start = self._n
        done = a
        while done < b:
            chunk, row = divmod(self._n, self._chunk_rows)
            if chunk == len(self._chunks):
                self._chunks.append(SampleColumns.empty(self._chunk_rows, self._state_dim))
            take = min(b - done, self._chunk_rows - row)
            cols.copy_rows_into(self._chunks[chunk], slice(done, done + take), row)
            done += take
            self._n += take
        humans = int(np.count_nonzero(cols.source[a:b] == Source.HUMAN))
        span = _Span(index, int(cols.kind[a]), start)
        span.length, span.human = b - a, humans
        span.t0, span.t1 = float(cols.t_s[a]), float(cols.t_s[b - 1])
        self._spans[index] = self._last = span
        self._human += humans
        if humans:
            self._generation += 1

    def _check_new(self, index: int) -> None:
        if index in self._spans:
            raise ValueError(f"episode {index} is not the latest one; episodes must be contiguous")

    def episodes(self) -> tuple[EpisodeSpan, ...]:
        """One summary per episode, in recording order (discarded ones left out)."""
        return tuple(s.frozen() for s in self._spans.values()
                     if s.length and s.index not in self._discarded)

    def discard(self, episode_index: int) -> int:
        """Take one episode out of D: its rows stay stored (row numbers do not move) but
        :meth:`training_arrays`, :meth:`recent_states`, :meth:`episodes` and
        :attr:`human_count` skip it from now on. Returns its human samples; KeyError if
        the episode is not here."""
        span = self._spans[episode_index]
        if episode_index in self._discarded:
            return 0
        self._discarded.add(episode_index)
        self._human -= span.human
        self._generation += 1
        return span.human

    @property
    def discarded(self) -> frozenset[int]:
        """Episodes taken out by :meth:`discard`."""
        return frozenset(self._discarded)

    def _kept(self, chunk: SampleColumns, n: int) -> np.ndarray | None:
        """Row mask of a chunk without the discarded episodes (None: nothing discarded)."""
        if not self._discarded:
            return None
        gone = np.fromiter(self._discarded, np.int64, len(self._discarded))
        return ~np.isin(chunk.episode_index[:n], gone)

    def episode_arrays(self, episode_index: int) -> SampleColumns:
        """A copy of one episode's samples; KeyError if it is not in the buffer."""
        span = self._spans[episode_index]
        return self._rows(span.start, span.start + span.length)

    def columns(self) -> SampleColumns:
        """A copy of every stored sample."""
        return self._rows(0, self._n)

    def training_arrays(
        self, kinds: Iterable[EpisodeKind] | None = None, *, pad_frame: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)``: state → human action for every HUMAN sample, as new float32 arrays.

        ``kinds`` keeps only samples from those episode kinds (DEMONSTRATION for the
        demonstrations, AUTONOMOUS for the interventions). Rows with a non-finite state or
        human action are left out: they cannot be regressed on. ``pad_frame``: Y is the
        human action relative to the pad's motion (forward and right minus the recorded
        ``pad_vel_heading_est_mps``; ``[features] command_frame = "pad"``), and rows
        without that estimate are left out too.
        """
        wanted = None if kinds is None else np.array(sorted({int(k) for k in kinds}), np.int8)
        xs, ys = [], []
        for chunk, n in self._filled():
            mask = chunk.source[:n] == Source.HUMAN
            if wanted is not None:
                mask &= np.isin(chunk.kind[:n], wanted)
            kept = self._kept(chunk, n)
            if kept is not None:
                mask &= kept
            x, y = chunk.state[:n][mask], chunk.human_targets(pad_frame)[:n][mask]
            ok = np.isfinite(x).all(axis=1) & np.isfinite(y).all(axis=1)
            xs.append(x[ok])
            ys.append(y[ok])
        if not xs:
            empty = np.empty((0, self._state_dim), np.float32)
            return empty, np.empty((0, ACTION_DIM), np.float32)
        return np.concatenate(xs), np.concatenate(ys)

    def recent_states(self, kind: EpisodeKind, n: int) -> np.ndarray:
        """The last ``n`` finite states of ``kind`` episodes that the human did not fly
        (what the policy saw on its own) — e.g. to re-place cue thresholds."""
        parts = []
        for chunk, rows in self._filled():
            mask = (chunk.kind[:rows] == int(kind)) & (chunk.source[:rows] != Source.HUMAN)
            kept = self._kept(chunk, rows)
            if kept is not None:
                mask &= kept
            x = chunk.state[:rows][mask]
            parts.append(x[np.isfinite(x).all(axis=1)])
        if not parts:
            return np.empty((0, self._state_dim), np.float32)
        return np.concatenate(parts)[-n:] if n > 0 else np.empty((0, self._state_dim), np.float32)

    def _filled(self) -> Iterable[tuple[SampleColumns, int]]:
        for i, chunk in enumerate(self._chunks):
            n = min(self._chunk_rows, self._n - i * self._chunk_rows)
            if n > 0:
                yield chunk, n

    def _rows(self, start: int, stop: int) -> SampleColumns:
        out = SampleColumns.empty(stop - start, self._state_dim)
        pos = start
        while pos < stop:
            chunk, row = divmod(pos, self._chunk_rows)
            take = min(stop - pos, self._chunk_rows - row)
            self._chunks[chunk].copy_rows_into(out, slice(row, row + take), pos - start)
            pos += take
        return out
