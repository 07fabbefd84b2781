"""The per-tick "why" columns of the dataset (format 2) and their per-episode summary.

Each tick records why it went as it did: the hold reason
(:class:`~aerolearn.core.types.HoldReason`), which envelope limits clamped the command
(:class:`~aerolearn.core.types.EnvelopeClamp` bits), whether inference missed its deadline,
the age of the vehicle telemetry and of the pad estimate, the gamepad's state and the
arbiter's authority. Files written before format 2 lack these columns; they read back with
"not recorded" values (:func:`fill_unrecorded`): hold reason UNRECORDED on the FAILSAFE
ticks (NONE elsewhere), authority -1, ages NaN, flags False.

:class:`WhySummary` is what episodes.jsonl keeps per episode (counts per reason, clamps,
misses, mean/max ages), so ``aerolearn dataset info`` needs no pass over the ticks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from aerolearn.core.types import EnvelopeClamp, EpisodeKind, HoldReason, Source
from aerolearn.data.buffer import SampleColumns

# column, SampleColumns field, arrow type (all scalar)
WHY_COLUMNS: tuple[tuple[str, str, pa.DataType], ...] = (
    ("hold_reason", "hold_reason", pa.int8()),
    ("envelope.clamp_mask", "envelope_clamp_mask", pa.uint8()),
    ("inference.deadline_missed", "deadline_missed", pa.bool_()),
    ("telemetry.age_s", "telemetry_age_s", pa.float32()),
    ("pad.obs_age_s", "pad_obs_age_s", pa.float32()),
    ("gamepad.connected", "gamepad_connected", pa.bool_()),
    ("gamepad.trigger", "gamepad_trigger", pa.bool_()),
    ("gamepad.age_s", "gamepad_age_s", pa.float32()),
    ("authority", "authority", pa.int8()),
)
CLAMP_BITS = tuple(b for b in EnvelopeClamp if b)


def why_features() -> dict[str, Any]:
    """info.json ``features`` entries of the why columns."""
    one = {"shape": [1]}
    age = {"dtype": "float32", **one, "names": None, "units": "s",
           "description": "inf: none received yet this episode; NaN: not recorded"}
    return {
        "hold_reason": {"dtype": "int8", **one, "names": [r.name for r in HoldReason]},
        "envelope.clamp_mask": {"dtype": "uint8", **one,
                                "names": {str(int(b)): str(b.name) for b in CLAMP_BITS},
                                "description": "bitmask of the envelope limits applied"},
        "inference.deadline_missed": {"dtype": "bool", **one, "names": None},
        "telemetry.age_s": dict(age), "pad.obs_age_s": dict(age), "gamepad.age_s": dict(age),
        "gamepad.connected": {"dtype": "bool", **one, "names": None},
        "gamepad.trigger": {"dtype": "bool", **one, "names": None},
        "authority": {"dtype": "int8", **one, "names": ["HUMAN", "AUTO", "LOCKOUT"],
                      "description": "-1: not recorded"},
    }


def fill_unrecorded(cols: SampleColumns) -> None:
    """Set the why fields of ``cols`` to "not recorded" (read from a format-1 file)."""
    failsafe = cols.source == int(Source.FAILSAFE)
    cols.hold_reason[...] = np.where(failsafe, int(HoldReason.UNRECORDED), 0)
    cols.envelope_clamp_mask[...] = 0
    for f in ("deadline_missed", "gamepad_connected", "gamepad_trigger"):
        getattr(cols, f)[...] = False
    for f in ("telemetry_age_s", "pad_obs_age_s", "gamepad_age_s"):
        getattr(cols, f)[...] = np.nan
    cols.authority[...] = -1


@dataclass(frozen=True, slots=True)
class AgeStats:
    """Mean and max of an age over the ticks where it was finite; ``missing``: the rest."""

    mean_s: float = math.nan
    max_s: float = math.nan
    n: int = 0
    missing: int = 0

    @staticmethod
    def of(ages: np.ndarray) -> AgeStats:
        a = np.asarray(ages, np.float64)
        ok = np.isfinite(a)
        if not ok.any():
            return AgeStats(missing=int(np.count_nonzero(~np.isnan(a))))
        return AgeStats(float(a[ok].mean()), float(a[ok].max()), int(ok.sum()),
                        int(np.count_nonzero(np.isinf(a))))

    @staticmethod
    def pooled(parts: list[AgeStats]) -> AgeStats:
        n = sum(p.n for p in parts)
        missing = sum(p.missing for p in parts)
        if not n:
            return AgeStats(missing=missing)
        mean = sum(p.mean_s * p.n for p in parts if p.n) / n
        return AgeStats(mean, max(p.max_s for p in parts if p.n), n, missing)

    def to_json(self) -> dict[str, Any]:
        return {"mean_s": _num(self.mean_s), "max_s": _num(self.max_s), "n": self.n,
                "missing": self.missing}

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> AgeStats:
        return AgeStats(_float(d.get("mean_s")), _float(d.get("max_s")), int(d.get("n", 0)),
                        int(d.get("missing", 0)))


@dataclass(frozen=True, slots=True)
class WhySummary:
    """One episode's why figures (episodes.jsonl ``why``); ``recorded`` False for ticks
    read from a format-1 file (then only the UNRECORDED hold count means anything)."""

    recorded: bool = False
    hold_reasons: dict[HoldReason, int] = field(default_factory=dict)
    clamped_ticks: int = 0
    clamps: dict[EnvelopeClamp, int] = field(default_factory=dict)
    deadline_misses: int = 0
    telemetry_age: AgeStats = AgeStats()
    pad_obs_age: AgeStats = AgeStats()
    gamepad_disconnected_ticks: int = 0
    trigger_ticks: int = 0
    takeovers: tuple[tuple[float, int, bool], ...] = ()  # (t_s, LEDs, buzzer) cued before

    @property
    def cued_takeovers(self) -> int:
        """Takeovers with a cue on (any LED or the buzzer) at the tick before."""
        return sum(1 for _, leds, buzz in self.takeovers if leds or buzz)

    @staticmethod
    def of(cols: SampleColumns) -> WhySummary:
        """The summary of an episode's ticks."""
        reasons = np.bincount(cols.hold_reason.astype(np.int64) % 256, minlength=256)
        mask = cols.envelope_clamp_mask.astype(np.int64)
        recorded = bool(len(cols)) and bool((cols.authority >= 0).all())
        return WhySummary(
            recorded=recorded,
            hold_reasons={HoldReason(i): int(n) for i, n in enumerate(reasons)
                          if n and i != HoldReason.NONE and i in _REASONS},
            clamped_ticks=int(np.count_nonzero(mask)),
            clamps={b: int(np.count_nonzero(mask & int(b))) for b in CLAMP_BITS
                    if np.any(mask & int(b))},
            deadline_misses=int(np.count_nonzero(cols.deadline_missed)),
            telemetry_age=AgeStats.of(cols.telemetry_age_s),
            pad_obs_age=AgeStats.of(cols.pad_obs_age_s),
            gamepad_disconnected_ticks=int(np.count_nonzero(~cols.gamepad_connected))
            if recorded else 0,
            trigger_ticks=int(np.count_nonzero(cols.gamepad_trigger)),
            takeovers=takeovers_of(cols),
        )

    @property
    def hold_ticks(self) -> int:
        return sum(self.hold_reasons.values())

    def to_json(self) -> dict[str, Any]:
        return {
            "recorded": self.recorded,
            "hold_reasons": {r.name: n for r, n in sorted(self.hold_reasons.items())},
            "clamped_ticks": self.clamped_ticks,
            "clamps": {str(b.name): n for b, n in sorted(self.clamps.items())},
            "deadline_misses": self.deadline_misses,
            "telemetry_age": self.telemetry_age.to_json(),
            "pad_obs_age": self.pad_obs_age.to_json(),
            "gamepad_disconnected_ticks": self.gamepad_disconnected_ticks,
            "trigger_ticks": self.trigger_ticks,
            "takeovers": [[_num(t), leds, buzz] for t, leds, buzz in self.takeovers],
        }

    @staticmethod
    def from_json(d: Mapping[str, Any] | None) -> WhySummary | None:
        """None for a line written before format 2 (no ``why``)."""
        if d is None:
            return None
        return WhySummary(
            recorded=bool(d["recorded"]),
            hold_reasons={HoldReason[k]: int(v) for k, v in d["hold_reasons"].items()},
            clamped_ticks=int(d["clamped_ticks"]),
            clamps={EnvelopeClamp[k]: int(v) for k, v in d["clamps"].items()},
            deadline_misses=int(d["deadline_misses"]),
            telemetry_age=AgeStats.from_json(d["telemetry_age"]),
            pad_obs_age=AgeStats.from_json(d["pad_obs_age"]),
            gamepad_disconnected_ticks=int(d.get("gamepad_disconnected_ticks", 0)),
            trigger_ticks=int(d.get("trigger_ticks", 0)),
            takeovers=tuple((_float(t), int(leds), bool(buzz))
                            for t, leds, buzz in d.get("takeovers", ())),
        )


def takeovers_of(cols: SampleColumns) -> tuple[tuple[float, int, bool], ...]:
    """Every tick where the human took authority in a non-demonstration episode (the
    previous tick was not HUMAN), with the cue the operator saw then: the LEDs and buzzer
    of the tick before. Says whether a cue was active at each intervention (issue 13)."""
    human = cols.source == int(Source.HUMAN)
    auto = cols.kind != int(EpisodeKind.DEMONSTRATION)
    idx = np.flatnonzero(human[1:] & ~human[:-1] & auto[1:]) + 1
    return tuple((float(cols.t_s[i]), int(cols.cue_leds[i - 1]), bool(cols.cue_buzzer[i - 1]))
                 for i in idx)


_REASONS = frozenset(int(r) for r in HoldReason)


def reasons_text(reasons: Mapping[HoldReason, int]) -> str:
    """``stale_pad 60, deadline_miss 2`` (most first), or ``none``."""
    items = sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))
    return ", ".join(f"{HoldReason(r).label} {n}" for r, n in items if n) or "none"


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _float(x: Any) -> float:
    return math.nan if x is None else float(x)
