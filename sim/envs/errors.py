"""Errors raised by :class:`sim.envs.repeat.RepeatEnv` for bad arguments, options and actions."""

from __future__ import annotations


class EnvConfigError(ValueError):
    """A constructor argument, reset option or action given to the env has a wrong value."""


class EnvArgumentTypeError(EnvConfigError, TypeError):
    """A constructor argument has the wrong type: a ``TypeError`` and an :class:`EnvConfigError`."""
