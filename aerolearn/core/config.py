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
import os
import stat
import tempfile
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from aerolearn.core.errors import ConfigError

T = TypeVar("T")


MAX_CONFIG_BYTES = 1 << 20
"""Configuration files are small; anything larger is not one (and is not read)."""


def read_regular_file(path: str | Path, *, key: str = "<file>", source: str = "") -> bytes:
    """The bytes of a regular file, or a ConfigError naming ``key``.

    Opened with ``O_NONBLOCK`` and checked with ``fstat`` before reading, so a directory,
    FIFO, socket or device is refused at once instead of raising or blocking the reader."""
    p = Path(path)
    where = source or str(p)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags)
    except FileNotFoundError:
        raise ConfigError(key, "file not found", source=where) from None
    except IsADirectoryError:
        raise ConfigError(key, "is a directory, not a file", source=where) from None
    except OSError as exc:
        raise ConfigError(key, f"cannot open: {exc.strerror}", source=where) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(key, "is a directory, not a file", source=where)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(key, "is not a regular file (a FIFO, socket or device); "
                              "refusing to read it", source=where)
        if st.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(key, f"is {st.st_size} bytes; a configuration file is at "
                              f"most {MAX_CONFIG_BYTES} bytes", source=where)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(key, f"cannot read: {exc.strerror}", source=where) from None
    finally:
        os.close(fd)


def load_toml(path: str | Path, *, key: str = "<file>", source: str = "") -> dict[str, Any]:
    """Read a TOML file; every way it can be unreadable becomes one ConfigError naming ``key``
    (missing, a directory or FIFO, not UTF-8, not TOML, nested too deep to parse)."""
    where = source or str(path)
    raw = read_regular_file(path, key=key, source=source)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(key, f"not UTF-8 text: byte 0x{raw[exc.start]:02x} on line {line}",
                          source=where) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(key, f"not valid TOML: {exc}", source=where) from None
    except RecursionError:
        raise ConfigError(key, "not valid TOML: arrays or tables nested too deep to parse",
                          source=where) from None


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
    missing = sorted(n for n, f in fields.items() if n not in data and f.init
                     and f.default is dataclasses.MISSING
                     and f.default_factory is dataclasses.MISSING)
    if missing:
        key = f"{prefix}.{missing[0]}" if prefix else missing[0]
        raise ConfigError(key, f"missing; this table needs {', '.join(missing)}", source=source)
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


def check_range(key: str, value: float, lo: float | None = None, hi: float | None = None,
                why: str = "") -> None:
    """Raise ConfigError unless lo <= value <= hi (either bound may be None); ``why`` says
    where the bounds come from (units, the physical or operational reason)."""
    if value != value or (lo is not None and value < lo) or (hi is not None and value > hi):
        if lo is None:
            allowed = f"<= {hi!r}"
        elif hi is None:
            allowed = f">= {lo!r}"
        else:
            allowed = f"[{lo!r}, {hi!r}]"
        note = f" ({why})" if why else ""
        raise ConfigError(key, f"got {value!r}; allowed: {allowed}{note}", value=value)


def check_file(key: str, path: Path) -> None:
    """Raise ConfigError unless ``path`` names an existing regular file."""
    if not path.exists():
        raise ConfigError(key, f"{str(path)!r}: file not found", value=str(path))
    if not path.is_file():
        raise ConfigError(key, f"{str(path)!r} is not a regular file", value=str(path))


def check_writable_dir(key: str, path: Path, source: str = "") -> None:
    """Raise a ConfigError naming ``key`` unless ``path`` is (or can be created as) a folder
    a file can be written in — a read-only disk, a file in the way or no permission is found
    before any flight or training starts, not at the first write. Creates nothing: the
    probe file goes into ``path`` or its nearest existing parent and is removed at once."""
    probe_dir = Path(path)
    while not probe_dir.exists() and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    try:
        if not probe_dir.is_dir():
            raise NotADirectoryError(20, f"{probe_dir} is a file, not a folder")
        fd, probe = tempfile.mkstemp(prefix=".aerolearn-write-test-", dir=probe_dir)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(key, f"{str(path)!r} is not a writable folder "
                          f"({exc.strerror or exc})", source=source, value=str(path)) from None


def resolve_config_path(path: str | Path, root: Path) -> Path:
    """A configuration path as given if it exists (or is absolute), else under ``root``."""
    p = Path(path)
    if not p.exists() and not p.is_absolute() and (root / p).exists():
        p = root / p
    return p


def check_dir_name(key: str, name: str) -> None:
    """Raise ConfigError unless ``name`` can name a folder (non-empty, no NUL, not a file)."""
    if not name.strip():
        raise ConfigError(key, "must name a folder, got an empty string", value=name)
    if "\0" in name:
        raise ConfigError(key, "must not contain a NUL byte", value=name)


UNIT_LIMITS: tuple[tuple[str, float, str], ...] = (
    ("_rad_s", 31.4, "rad/s; PX4's rate limits stop at 1800°/s"),
    ("_per_s", 100.0, "1/s"),
    ("_mps", 20.0, "m/s; faster than any landing approach"),
    ("_hz", 10_000.0, "Hz"),
    ("_rad", 6.3, "rad, one turn"),
    ("_m", 1000.0, "m, within the operator's line of sight"),
    ("_s", 600.0, "s; no wait in a landing session is longer than 10 min"),
)
"""Upper bounds by a key's unit suffix, for tables of timeouts, distances and speeds."""


def check_unit_limit(key: str, value: float) -> None:
    """Raise ConfigError if ``value`` exceeds the bound :data:`UNIT_LIMITS` gives its unit."""
    for suffix, hi, why in UNIT_LIMITS:
        if key.endswith(suffix):
            check_range(key, value, None, hi, why)
            return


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
