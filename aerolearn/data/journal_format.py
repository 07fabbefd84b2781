"""The journal's on-disk format: one episode's records, encoded, decoded and read back.

Kept apart from the writer thread (:mod:`aerolearn.data.journal`): reading a journal back, as
crash recovery in :mod:`aerolearn.data.recorder` does, needs only the format. One append-only
file per episode, ``journal/episode_{index:06d}.journal`` (:func:`journal_path`)::

    header  "ALJRNL\\r\\n" u16 version u16 state_dim u32 record_size u32 episode_index
            u32 meta_len, meta (opaque JSON from the recorder), u32 CRC32 of all before
    sample  "ALS1" f64 t_s u32 episode u32 frame u8 kind u8 source u8 cue_leds u8 buzzer
            i32 policy_version f32 uncertainty 4f action 4f human 4f mean 4f std
            3f truth vehicle 3f truth pad {state_dim}f state,
            (version 2:) u8 hold_reason u8 clamp_mask u8 deadline_missed u8 gamepad_connected
            u8 gamepad_trigger i8 authority f32 telemetry_age f32 pad_obs_age f32 gamepad_age,
            (version 3:) 2f pad velocity in the heading frame,
            u32 CRC32 of the record
    end     "ALE1" u32 len, payload (opaque JSON: outcome), u32 CRC32   (episode finished)

All little-endian, fixed size per sample (version 3: 150 + 4·state_dim bytes; versions 1
and 2, still read after an upgrade, 124 and 142 + 4·state_dim, what they lack "not
recorded"). A reader
stops at the first record that is short, has a bad magic or a bad CRC: a torn tail costs
only itself.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerolearn.core.errors import JournalError
from aerolearn.core.types import NAN2, EpisodeKind, HoldReason, Sample, Source

FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
FILE_MAGIC = b"ALJRNL\r\n"
SAMPLE_MAGIC = b"ALS1"
END_MAGIC = b"ALE1"
MAX_PAYLOAD_BYTES = 1 << 20
_HEADER = struct.Struct("<8sHHIII")
_U32 = struct.Struct("<I")
_END = struct.Struct("<4sI")


class RecordCodec:
    """Encodes and decodes one sample record for a given state width."""

    def __init__(self, state_dim: int, version: int = FORMAT_VERSION) -> None:
        self.state_dim = state_dim
        self.version = version
        why = ("BB???bfff" if version >= 2 else "") + ("2f" if version >= 3 else "")
        self._body = struct.Struct(f"<4sdIIBBB?if4f4f4f4f3f3f{state_dim}f{why}")
        self.record_size = self._body.size + _U32.size

    def encode(self, s: Sample) -> bytes:
        """The record for ``s``; floats beyond float32 range become ±inf, as in the buffer."""
        floats = (
            s.uncertainty, *s.action, *s.human_action, *s.policy_mean, *s.policy_std,
            *s.truth_vehicle_pos_ned_m, *s.truth_pad_pos_ned_m, *s.state,
        )
        if len(s.state) != self.state_dim:
            raise ValueError(f"state has {len(s.state)} values, journal expects {self.state_dim}")
        head = (SAMPLE_MAGIC, s.t_s, s.episode_index, s.frame_index, s.kind, s.source,
                s.cue_leds, s.cue_buzzer, s.policy_version)
        v2 = self.version >= 2
        flags: tuple[int, ...] = (int(s.hold_reason), s.envelope_clamp_mask, s.deadline_missed,
                                  s.gamepad_connected, s.gamepad_trigger,
                                  s.authority) if v2 else ()
        ages: tuple[float, ...] = (s.telemetry_age_s, s.pad_obs_age_s,
                                   s.gamepad_age_s) if v2 else ()
        if self.version >= 3:
            ages = (*ages, *s.pad_vel_heading_est_mps)
        try:
            body = self._body.pack(*head, *floats, *flags, *ages)
        except OverflowError:
            with np.errstate(over="ignore"):
                f32 = np.asarray((*floats, *ages), np.float32).tolist()
                body = self._body.pack(*head, *f32[: len(floats)], *flags, *f32[len(floats):])
        return body + _U32.pack(zlib.crc32(body))

    def decode(self, data: bytes | memoryview, offset: int) -> Sample | None:
        """The sample at ``offset``, or None if it is short, corrupt or not a sample."""
        rec = data[offset : offset + self.record_size]
        if len(rec) < self.record_size:
            return None
        (crc,) = _U32.unpack_from(rec, self._body.size)
        if zlib.crc32(rec[: self._body.size]) != crc:
            return None
        v = self._body.unpack_from(rec)
        if v[0] != SAMPLE_MAGIC or v[4] not in _KINDS or v[5] not in _SOURCES:
            return None
        f = v[9:]
        d = self.state_dim
        base = Sample(
            t_s=v[1], episode_index=v[2], frame_index=v[3], kind=EpisodeKind(v[4]),
            source=Source(v[5]), cue_leds=v[6], cue_buzzer=v[7], policy_version=v[8],
            uncertainty=f[0], action=f[1:5], human_action=f[5:9], policy_mean=f[9:13],
            policy_std=f[13:17], truth_vehicle_pos_ned_m=f[17:20], truth_pad_pos_ned_m=f[20:23],
            state=tuple(f[23 : 23 + d]),
        )
        if self.version < 2:
            return base
        w = v[9 + 23 + d:]
        if w[0] not in _REASONS:
            return None
        return dataclasses.replace(
            base, hold_reason=HoldReason(w[0]), envelope_clamp_mask=w[1], deadline_missed=w[2],
            gamepad_connected=w[3], gamepad_trigger=w[4], authority=w[5], telemetry_age_s=w[6],
            pad_obs_age_s=w[7], gamepad_age_s=w[8],
            pad_vel_heading_est_mps=(w[9], w[10]) if self.version >= 3 else NAN2)


_REASONS = frozenset(int(r) for r in HoldReason)
_KINDS = frozenset(int(k) for k in EpisodeKind)
_SOURCES = frozenset(int(s) for s in Source)


def encode_header(episode_index: int, state_dim: int, meta_json: bytes,
                  version: int = FORMAT_VERSION) -> bytes:
    """File header: magic, version, widths, the episode and the recorder's metadata
    (``version`` 1 only to test that old journals still recover)."""
    codec = RecordCodec(state_dim, version)
    fixed = _HEADER.pack(FILE_MAGIC, version, state_dim, codec.record_size,
                         episode_index, len(meta_json))
    body = fixed + meta_json
    return body + _U32.pack(zlib.crc32(body))


def encode_end(payload: bytes) -> bytes:
    """End-of-episode record carrying the recorder's outcome payload."""
    body = _END.pack(END_MAGIC, len(payload)) + payload
    return body + _U32.pack(zlib.crc32(body))


@dataclass(frozen=True, slots=True)
class JournalContents:
    """What a journal file holds, up to its first torn or corrupt record."""

    path: Path
    episode_index: int | None  # None: header unreadable (then nothing else is trusted)
    state_dim: int | None
    meta_json: bytes
    samples: tuple[Sample, ...]
    end_json: bytes | None  # the end record's payload if the episode was ended
    torn: bool  # stopped before the end of the file
    valid_bytes: int
    file_bytes: int


def read_journal(path: str | Path) -> JournalContents:
    """Read ``path`` up to the first bad record; never raises on a torn or corrupt tail.

    Raises JournalError only for a readable header of an unsupported format version (the
    file must then be kept for a newer aerolearn, not treated as empty).
    """
    p = Path(path)
    data = p.read_bytes()
    hdr = _parse_header(data, p)
    if hdr is None:
        return JournalContents(p, None, None, b"", (), None, bool(data), 0, len(data))
    episode, state_dim, meta, off, version = hdr
    codec = RecordCodec(state_dim, version)
    samples: list[Sample] = []
    end: bytes | None = None
    while off < len(data):
        magic = data[off : off + 4]
        if magic == SAMPLE_MAGIC:
            s = codec.decode(data, off)
            if s is None or s.episode_index != episode:
                break
            samples.append(s)
            off += codec.record_size
            continue
        if magic == END_MAGIC:
            end, off = _parse_end(data, off)
        break
    return JournalContents(p, episode, state_dim, meta, tuple(samples), end,
                           off < len(data), off, len(data))


def recover_journal(path: str | Path) -> list[Sample]:
    """The samples of a journal file up to its first torn or corrupt record."""
    return list(read_journal(path).samples)


def _parse_header(data: bytes, path: Path) -> tuple[int, int, bytes, int, int] | None:
    if len(data) < _HEADER.size or data[:8] != FILE_MAGIC:
        return None
    _, version, state_dim, rec_size, episode, meta_len = _HEADER.unpack_from(data)
    end = _HEADER.size + meta_len
    if meta_len > MAX_PAYLOAD_BYTES or len(data) < end + 4:
        return None
    if zlib.crc32(data[:end]) != _U32.unpack_from(data, end)[0]:
        return None
    if version not in READABLE_VERSIONS:
        raise JournalError(f"{path}: journal format version {version}, this aerolearn reads "
                           f"{', '.join(map(str, READABLE_VERSIONS))}; file left untouched")
    if state_dim < 1 or rec_size != RecordCodec(state_dim, version).record_size:
        return None
    return episode, state_dim, data[_HEADER.size : end], end + 4, version


def _parse_end(data: bytes, off: int) -> tuple[bytes | None, int]:
    if len(data) < off + _END.size:
        return None, off
    _, n = _END.unpack_from(data, off)
    stop = off + _END.size + n
    if n > MAX_PAYLOAD_BYTES or len(data) < stop + 4:
        return None, off
    if zlib.crc32(data[off:stop]) != _U32.unpack_from(data, stop)[0]:
        return None, off
    return bytes(data[off + _END.size : stop]), stop + 4


def journal_path(journal_dir: Path, episode_index: int) -> Path:
    return journal_dir / f"episode_{episode_index:06d}.journal"
