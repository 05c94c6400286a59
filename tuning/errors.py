"""Errors a user can act on."""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad input: a config value, a CLI flag, a plant parameter or a bound.

    The message is one line that names the key, says what is wrong and what would be right,
    e.g. ``plant.ms must be a finite number > 0 (got -243)``.
    """
