"""Degeneracy of a scan registration: the perception library's :mod:`lasersam.degeneracy`.

The localizer (:mod:`sim.robot.registration`) and LaserSAM's self-check
(:mod:`lasersam.align`) analyse their Hessians with the same code; it lives in the perception
library, which does not import the simulator. This module re-exports it under its old name.
"""

from lasersam.degeneracy import (
    DEGENERATE_BELOW,
    LEVER_M,
    Degeneracy,
    analyze,
    remap,
    se3_to_vector,
    vector_to_se3,
)

__all__ = ["DEGENERATE_BELOW", "LEVER_M", "Degeneracy", "analyze", "remap", "se3_to_vector",
           "vector_to_se3"]
