"""One exception hierarchy for aerolearn; each error carries where it came from."""

from __future__ import annotations


class AerolearnError(Exception):
    """Base of every error aerolearn raises on purpose."""


class ConfigError(AerolearnError):
    """A configuration value is missing, of the wrong type or outside what is allowed."""

    def __init__(self, key: str, message: str, *, source: str = "", value: object = None) -> None:
        self.key = key
        self.source = source
        self.value = value
        self.detail = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}[{key}] {message}")

    def with_prefix(self, prefix: str, source: str = "") -> ConfigError:
        """The same error with the enclosing table's key in front (``trainer.epochs``)."""
        key = f"{prefix}.{self.key}" if prefix else self.key
        return ConfigError(key, self.detail, source=source or self.source, value=self.value)


class CheckpointError(AerolearnError):
    """A policy checkpoint is corrupt, unreadable or incompatible with this configuration."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"refusing checkpoint {path}: {reason}")


class JournalError(AerolearnError):
    """The on-disk journal or dataset could not be written or read."""


class LinkError(AerolearnError):
    """The flight-stack link failed: no connection, command refused, timeout."""

    def __init__(self, link: str, message: str) -> None:
        self.link = link
        super().__init__(f"{link}: {message}")


class TrainerError(AerolearnError):
    """Training failed or produced weights that did not pass validation."""


class GamepadError(AerolearnError):
    """The gamepad is missing, unmapped or disconnected."""
