"""The LiDAR a detector works with, and the tolerances that follow from its beam pattern.

LaserSAM's defaults were set on an Ouster OS1-128: 128 beams 0.354 deg apart, 512 or 1024
columns (0.70 or 0.35 deg), 2 cm range noise. A sparser sensor samples every surface more
coarsely: fewer points on an object, rings farther apart on the ground and on walls, wider gaps
between a ray and the map's nearest ray. :func:`sensor_tolerances` scales the tolerances that
depend on that sampling from the beam pattern in use (:class:`BeamPattern`: its elevation
table, its columns, its range noise); on the OS1-128 (either column mode) it returns the
config unchanged, and no tolerance is ever tightened below the config's own.

With the angular steps ``de`` (the median gap of the elevation table) and ``da``
(``360 / columns``), their ratios to the reference's ``re = max(1, de / 0.354)`` and
``ra = max(1, da / 0.703)``, the reference range ``R = 15 m`` (the middle of the 30 m the 3D
difference covers) and the range noise ``s``:

- ``min_cluster_points``: an object's points scale as ``1 / (re ra)``; at least 3.
- ``cluster_radius_m``: at least the gap between two rings at ``R`` (``R de``), so that an
  object's rings join one component.
- ``cut_radius_m``: at least half that gap (a mask is cut back to its evidence, ring by ring).
- ``visibility.window_az``: the free-space test compares a ray with the map's rays within half
  a column each side (``ceil(da / 2 / bin)`` cells). Not ``window_el``: widened to half a
  beam step (2 cells on the VLP-16) it compares a ray with the next ring's range, and cost 1.0
  point of IoU on the VLP-16 over the shipped suite; the surface test takes those points.
- ``diff_threshold_m``, ``visibility.margin_m``, ``visibility.surface_m``: at least 15, 20 and
  6 times the range noise (the reference's 0.3, 0.4 and 0.12 m at 2 cm).
- ``surface_radius_m`` (the surface test, :meth:`lasersam.change.LaserSAM._on_surface`): at
  least the gap between two rings at 30 m, where the sparsest rings are farthest apart.

What depends on the range of each point is left to the tests that take it: the visibility
margin's ``rel_margin * r`` and the surface test, which asks of a point between two rings only
that it lie on the map's surface.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

#: the reference sensor the defaults were set on: the OS1-128's elevation step [deg] (45 deg
#: over 127 gaps) and its 512-column mode's azimuth step [deg] (the coarser of its two modes
#: the shipped suite runs)
REF_ELEVATION_STEP_DEG = 45.0 / 127.0
REF_AZIMUTH_STEP_DEG = 360.0 / 512.0
REF_RANGE_NOISE_M = 0.02
REF_RANGE_M = 15.0  # the middle of the 3D difference's 30 m
FAR_RANGE_M = 30.0


class BeamPattern(BaseModel):
    """A spinning LiDAR's beam pattern: what the tolerances scale with.

    ``elevations_deg``: the beams' elevations [deg] (any order); ``columns``: firings per turn;
    ``range_noise_m``: 1-sigma range noise [m].
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    elevations_deg: Annotated[list[float], Field(min_length=1, max_length=4096)]
    columns: Annotated[int, Field(ge=8, le=65536)]
    range_noise_m: Annotated[float, Field(ge=0, le=1.0)] = REF_RANGE_NOISE_M

    @field_validator("elevations_deg")
    @classmethod
    def _in_range(cls, v: list[float]) -> list[float]:
        if any(not -90.0 <= e <= 90.0 for e in v):
            raise ValueError("elevations must lie within [-90, 90] deg")
        return v

    @property
    def elevation_step_deg(self) -> float:
        """The median gap between neighbouring beams [deg] (one beam: the reference's)."""
        el = np.unique(np.asarray(self.elevations_deg, np.float64))
        return float(np.median(np.diff(el))) if len(el) > 1 else REF_ELEVATION_STEP_DEG

    @property
    def azimuth_step_deg(self) -> float:
        """The gap between neighbouring columns [deg]."""
        return 360.0 / self.columns

    @classmethod
    def uniform(cls, beams: int, elevation_min_deg: float, elevation_max_deg: float,
                columns: int, range_noise_m: float = REF_RANGE_NOISE_M) -> BeamPattern:
        """A pattern of ``beams`` elevations spread evenly from min to max."""
        el = np.linspace(elevation_min_deg, elevation_max_deg, beams) if beams > 1 \
            else np.array([0.5 * (elevation_min_deg + elevation_max_deg)])
        return cls(elevations_deg=[float(e) for e in el], columns=columns,
                   range_noise_m=range_noise_m)


def _ratio(value: float, reference: float) -> float:
    """``value / reference`` when it is above 1 (beyond rounding), else 1."""
    return value / reference if value > reference * (1.0 + 1e-6) else 1.0


def sensor_tolerances(config: Any, pattern: BeamPattern | None) -> Any:
    """``config`` (a :class:`~lasersam.config.LaserSAMConfig`) with the tolerances of ``pattern``.

    See the module docstring for the rules. ``pattern`` None, or a pattern no sparser or
    noisier than the reference, returns ``config`` itself.
    """
    if pattern is None:
        return config
    de, da = pattern.elevation_step_deg, pattern.azimuth_step_deg
    re_, ra = _ratio(de, REF_ELEVATION_STEP_DEG), _ratio(da, REF_AZIMUTH_STEP_DEG)
    if re_ == 1.0 and ra == 1.0 and _ratio(pattern.range_noise_m, REF_RANGE_NOISE_M) == 1.0:
        return config
    gap_ref = REF_RANGE_M * math.radians(de)  # between two rings at the reference range
    vis = config.visibility
    s = pattern.range_noise_m
    update = {
        "min_cluster_points": max(min(3, config.min_cluster_points),
                                  round(config.min_cluster_points / (re_ * ra))),
        "cluster_radius_m": max(config.cluster_radius_m, gap_ref),
        "cut_radius_m": max(config.cut_radius_m, 0.5 * gap_ref),
        "diff_threshold_m": max(config.diff_threshold_m, 15.0 * s),
        "surface_radius_m": (max(config.surface_radius_m, FAR_RANGE_M * math.radians(de))
                             if config.surface_radius_m > 0 else 0.0),
        "visibility": vis.model_copy(update={
            "window_az": min(20, max(vis.window_az, math.ceil(da / 2.0 / vis.bin_deg))),
            "margin_m": max(vis.margin_m, 20.0 * s),
            "surface_m": min(2.0, max(vis.surface_m, 6.0 * s)),
        }),
    }
    return config.model_copy(update=update)
