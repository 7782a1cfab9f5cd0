"""The project's own error type: every bad input a user can give raises it."""

from __future__ import annotations

__all__ = ["PosekitError", "ConfigError"]


class PosekitError(ValueError):
    """A bad argument, condition, config or artifact, with a message that says what is allowed."""


class ConfigError(PosekitError):
    """A study configuration that does not validate; the message names the field's path."""
