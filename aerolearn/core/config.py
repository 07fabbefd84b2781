"""Frozen-dataclass configuration loaded from TOML and checked at load.

Each module owns the dataclass of its own section (``PolicyConfig`` in ``policy.py``, ...).
:func:`from_mapping` builds one from a TOML table: it converts ints to floats, lists to
tuples, recurses into nested dataclasses, rejects unknown keys, and re-raises any
:class:`~aerolearn.core.errors.ConfigError` from ``__post_init__`` with the full dotted key and
the file name, so the operator sees ``configs/sitl.toml: [trainer.epochs] must be >= 1``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from aerolearn.core.errors import ConfigError

T = TypeVar("T")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing file or a syntax error becomes a ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("<file>", "file not found", source=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("<file>", f"not valid TOML: {exc}", source=str(p)) from None


def from_mapping(cls: type[T], data: Mapping[str, Any], *, prefix: str = "", source: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``; errors name the dotted key."""
    if not isinstance(data, Mapping):
        raise ConfigError(prefix or "<root>", f"must be a table, got {data!r}", source=source)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(key, f"unknown key; allowed: {', '.join(sorted(fields))}", source=source)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(hints[name], value, key, source)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise exc.with_prefix(prefix, source) from None


def _convert(tp: Any, value: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return from_mapping(tp, value, prefix=key, source=source)
    if origin is typing.Literal:
        if value not in args:
            allowed = ", ".join(repr(a) for a in args)
            raise ConfigError(key, f"got {value!r}; allowed: {allowed}", source=source, value=value)
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for a in args:
            if a is type(None):
                if value is None:
                    return None
                continue
            try:
                return _convert(a, value, key, source)
            except ConfigError as exc:
                errors.append(exc.detail)
        raise ConfigError(key, "; ".join(errors), source=source, value=value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(key, f"must be a list, got {value!r}", source=source, value=value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]", source) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(
                key, f"must have {len(args)} entries, got {len(value)}", source=source
            )
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_convert(a, v, f"{key}[{i}]", source) for i, (a, v) in pairs)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(key, f"must be a table, got {value!r}", source=source)
        return {str(k): _convert(args[1], v, f"{key}.{k}", source) for k, v in value.items()}
    return _scalar(tp, value, key, source)


def _scalar(tp: Any, value: Any, key: str, source: str) -> Any:
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}", source=source)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, f"must be a number, got {value!r}", source=source, value=value)
        if not math.isfinite(value):
            raise ConfigError(key, f"must be finite, got {value!r}", source=source, value=value)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {value!r}", source=source, value=value)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}", source=source, value=value)
        return value
    raise ConfigError(key, f"unsupported config type {tp!r}", source=source)


# ---- checks for __post_init__ ------------------------------------------------------------


def check_range(key: str, value: float, lo: float | None = None, hi: float | None = None) -> None:
    """Raise ConfigError unless lo <= value <= hi (either bound may be None)."""
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        raise ConfigError(key, f"got {value!r}; allowed: [{lo_s}, {hi_s}]", value=value)


def check_positive(key: str, value: float) -> None:
    """Raise ConfigError unless value > 0."""
    if not value > 0:
        raise ConfigError(key, f"got {value!r}; must be > 0", value=value)


def check_choice(key: str, value: object, allowed: Iterable[object]) -> None:
    """Raise ConfigError unless value is one of ``allowed``."""
    allowed = list(allowed)
    if value not in allowed:
        names = ", ".join(repr(a) for a in allowed)
        raise ConfigError(key, f"got {value!r}; allowed: {names}", value=value)


def check_increasing(key: str, values: tuple[float, ...]) -> None:
    """Raise ConfigError unless values are strictly increasing."""
    if any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ConfigError(key, f"must be strictly increasing, got {list(values)}", value=values)


def check_cpus(key: str, cpus: tuple[int, ...]) -> None:
    """Raise ConfigError unless ``cpus`` are distinct CPU numbers (empty is allowed)."""
    if any(c < 0 or c > 1023 for c in cpus) or len(set(cpus)) != len(cpus):
        raise ConfigError(key, f"needs distinct CPU numbers 0–1023, got {list(cpus)}",
                          value=cpus)


def load_backend(spec: str) -> Any:
    """Import ``"package.module:Attr"`` and return ``Attr`` — how every registry (links,
    gamepads, cue sinks) names its backends, so hardware packages load only when chosen."""
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)
