"""Types shared by the world builder, the LiDAR and the episode runner.

Ground truth flows geom -> instance -> (class, changed). The world builder fills a
:class:`GeomLabels` with one entry per MuJoCo geom; the LiDAR copies those labels onto each
return. Classes and their LiDAR reflectivities are defined once, here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

# Semantic classes. Index = class id stored per geom and per LiDAR return.
CLASS_NAMES: tuple[str, ...] = (
    "none",  # 0: no hit / unlabeled
    "ground",
    "tree",
    "rock",
    "pole",
    "wall",
    "building",
    "cone",
    "mannequin",
    "sign",
    "pedestrian",
    "box",
    "barrel",
    "vehicle",
    "clutter",  # snow/rain returns
)
CLASS_ID: dict[str, int] = {n: i for i, n in enumerate(CLASS_NAMES)}

# Diffuse LiDAR reflectivity per class, in [0, 1] (Lambertian albedo at 865 nm, roughly).
# Retroreflective parts (sign face, cone stripes) are modelled by per-geom overrides > 1.
REFLECTIVITY: dict[str, float] = {
    "none": 0.0,
    "ground": 0.25,
    "tree": 0.12,  # bark and foliage: low
    "rock": 0.3,
    "pole": 0.4,
    "wall": 0.5,
    "building": 0.45,
    "cone": 0.55,
    "mannequin": 0.35,
    "sign": 0.6,
    "pedestrian": 0.3,
    "box": 0.5,
    "barrel": 0.45,
    "vehicle": 0.3,
    "clutter": 0.05,
}
RETROREFLECTIVE = 4.0  # reflectivity given to retroreflective sheeting (sign face, cone stripes)


@dataclass
class GeomLabels:
    """Per-geom ground truth, indexed by MuJoCo geom id (arrays of length ``model.ngeom``).

    instance: int32 instance id (0 = ground/none); cls: int16 class id (``CLASS_NAMES``);
    changed: bool, True for objects present only in the repeat; reflectivity: float32;
    lidar_visible: bool, False for geoms the LiDAR must not see (the vehicle's own body,
    except struts that really block the view); moving: bool, geoms on kinematic movers.
    """

    instance: np.ndarray
    cls: np.ndarray
    changed: np.ndarray
    reflectivity: np.ndarray
    lidar_visible: np.ndarray
    moving: np.ndarray

    @classmethod
    def empty(cls, ngeom: int) -> GeomLabels:
        """All-zero labels for ``ngeom`` geoms, every geom visible and static."""
        return cls(
            instance=np.zeros(ngeom, np.int32),
            cls=np.zeros(ngeom, np.int16),
            changed=np.zeros(ngeom, bool),
            reflectivity=np.zeros(ngeom, np.float32),
            lidar_visible=np.ones(ngeom, bool),
            moving=np.zeros(ngeom, bool),
        )


@dataclass(frozen=True)
class InstanceInfo:
    """One object instance in the world (for metrics and plots). xy in world frame [m].

    height_m: top above the ground [m] (0: not computed, e.g. walls); removed: a teach object
    absent in this (repeat) world, kept as LiDAR-invisible, contact-free geoms so that geom and
    instance ids match the teach world's; drivable: a change lower than the vehicle's ground
    clearance (not an obstacle, no contacts).
    """

    id: int
    cls: str
    name: str
    changed: bool
    xy: tuple[float, float]
    radius_m: float
    height_m: float = 0.0
    removed: bool = False
    drivable: bool = False


class Mover(Protocol):
    """A kinematic body (a pedestrian) whose world pose is a known function of time."""

    body_id: int
    geom_ids: np.ndarray  # (k,) int geom ids attached to the body

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        """World pose T_world_body at times ``t`` (n,) [s]: (n, 4, 4) float64."""
        ...


@dataclass
class WorldInfo:
    """What a LiDAR and a runner need to know about a built world besides the MjModel."""

    labels: GeomLabels
    instances: list[InstanceInfo] = field(default_factory=list)
    movers: list[Mover] = field(default_factory=list)
