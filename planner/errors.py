"""Errors raised by the planner package (all are ``ValueError`` subclasses)."""

from __future__ import annotations


class PlannerInputError(ValueError):
    """Bad input to a planner-package function: wrong shape, NaN, too few points, ..."""


class OutsideCorridorError(PlannerInputError):
    """The robot is farther from the teach path than the corridor allows."""
