"""Seeded long routes for ``lasersam bench scale``: a forest and a lot of any length.

:func:`scale_scenario` makes a scenario dict whose route (the waypoint polyline) is
``length_m`` long: legs of :data:`LEG_M` along +x, each turning to a seeded lateral offset
within :data:`WANDER_M` (the route meanders; its smoothed form is a little shorter, by the
corner cuts), folded into rows of :data:`ROW_M` beyond that (:func:`route_waypoints`). A
change stands every :data:`CHANGE_EVERY_M` along the (smoothed) route from
:data:`FIRST_CHANGE_M` until :data:`CHANGE_END_MARGIN_M` before its end (cones, mannequins
and signs in turn, on or near the path). The world's extent covers the route with
:data:`EXTENT_MARGIN_M` all round; trees (forest) or poles and static look-alikes (lot) are
scattered at the densities of the shipped ``forest`` and ``flat_lot`` scenarios, so a longer
route has a proportionally larger world. The same (kind, length, seed) gives the same dict.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.geometry.route import Route

KINDS = ("forest", "lot")
LEG_M = 25.0  # route leg length [m] (the last leg is cut to the asked length)
WANDER_M = 8.0  # lateral offsets of the waypoints within +-this [m]
ROW_M = 1000.0  # x length of a row before the route turns into the next one [m]
ROW_PITCH_M = 50.0  # distance between the rows' centre lines [m]
CHANGE_EVERY_M = 25.0  # one change per this much route [m]
FIRST_CHANGE_M = 12.5  # arc length of the first change [m]
CHANGE_END_MARGIN_M = 8.0  # no change this close to the route's end [m]
EXTENT_MARGIN_M = 20.0  # world extent beyond the route's bounding box, each side [m]
MIN_LENGTH_M = 20.0
MAX_LENGTH_M = 20_000.0
# (type, lateral offset [m], yaw [deg]) in turn: on the path, beside it, farther off
_CHANGES = (("cone", 0.3, 0.0), ("mannequin", -0.6, 90.0), ("cone", 1.8, 0.0),
            ("sign", 1.2, 180.0), ("cone", -0.4, 0.0))
# densities of the shipped scenarios: forest.toml (90 x 50 m: 15 rocks), flat_lot.toml
# (70 x 50 m: 8 poles)
_ROCKS_PER_M2 = 15 / 4500.0
_POLES_PER_M2 = 8 / 3500.0


def route_waypoints(length_m: float, seed: int) -> np.ndarray:
    """(n,2) waypoints [m] of a meandering polyline exactly ``length_m`` long, from the seed.

    Legs of :data:`LEG_M` go along +x, each to a seeded lateral offset within :data:`WANDER_M`
    of the row's centre line; a row ends at :data:`ROW_M` of x, where the route turns through
    a :data:`ROW_PITCH_M` connector into the next row, driven the other way (a long route
    folds into a field whose extent stays within the world's bounds).
    """
    if not MIN_LENGTH_M <= length_m <= MAX_LENGTH_M:
        raise ValueError(f"route length must be in [{MIN_LENGTH_M:g}, {MAX_LENGTH_M:g}] m, "
                         f"got {length_m:g}")
    rng = np.random.default_rng([int(seed), 37])
    pts = [np.zeros(2)]
    left = float(length_m)
    row, direction = 0, 1.0
    while left > 1e-9:
        here = pts[-1]
        room = ROW_M - here[0] if direction > 0 else here[0]
        if room >= 2 * LEG_M:
            y = row * ROW_PITCH_M + float(rng.uniform(-WANDER_M, WANDER_M))
            dy = y - here[1]
            steps = [np.array([direction * math.sqrt(max(LEG_M**2 - dy**2, 1.0)), dy])]
        else:  # to the row's end on its centre line, then across to the next row
            steps = [np.array([direction * room, row * ROW_PITCH_M - here[1]]),
                     np.array([0.0, ROW_PITCH_M])]
            row, direction = row + 1, -direction
        for step in steps:
            seg = float(np.linalg.norm(step))
            if seg >= left:
                step, seg = step * (left / seg), left
            pts.append(pts[-1] + step)
            left -= seg
            if left <= 1e-9:
                break
    xy = np.stack(pts)
    return xy - (xy.min(axis=0) + xy.max(axis=0)) / 2.0  # centred on the world's origin


def polyline_length(xy: np.ndarray) -> float:
    """Length of the polyline ``xy`` (n,2) [m]."""
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def change_arcs(length_m: float) -> list[float]:
    """Arc lengths [m] of the changes along a (smoothed) route of ``length_m``."""
    last = length_m - CHANGE_END_MARGIN_M
    n = max(0, math.floor((last - FIRST_CHANGE_M) / CHANGE_EVERY_M) + 1)
    return [FIRST_CHANGE_M + i * CHANGE_EVERY_M for i in range(n)]


def scale_scenario(kind: str, length_m: float, seed: int = 0) -> dict[str, Any]:
    """The scenario dict of a ``kind`` ("forest" or "lot") route of ``length_m`` [m]."""
    if kind not in KINDS:
        raise ValueError(f"route kind must be one of {', '.join(KINDS)}, got {kind!r}")
    xy = route_waypoints(length_m, seed)
    # the smoothed route (what the world and the changes' arc lengths use) cuts the corners
    smoothed_m = Route(xy, 0.25, 6.0).length
    span = xy.max(axis=0) - xy.min(axis=0)
    extent = [round(float(span[0]) + 2 * EXTENT_MARGIN_M, 1),
              round(float(span[1]) + 2 * EXTENT_MARGIN_M, 1)]
    area = extent[0] * extent[1]
    changes = []
    for i, s in enumerate(change_arcs(smoothed_m)):
        typ, q, yaw = _CHANGES[i % len(_CHANGES)]
        changes.append({"type": typ, "along": [s, q], **({"yaw_deg": yaw} if yaw else {})})
    speed = 1.0
    sc: dict[str, Any] = {
        "name": f"scale_{kind}_{length_m:g}m",
        "description": f"bench scale: seeded {kind} route of {length_m:g} m, a change every "
                       f"{CHANGE_EVERY_M:g} m",
        "seed": int(seed),
        "world": {"extent_m": extent},
        "route": {"waypoints": xy.round(3).tolist(), "spacing_m": 0.25,
                  "smoothing_radius_m": 6.0},
        "teach": {"keyframe_spacing_m": 1.0, "submap_neighbours": 3, "submap_voxel_m": 0.1,
                  "speed_mps": speed,
                  "timeout_s": min(36_000.0, round(2.0 * length_m / speed + 120.0))},
        "repeat": {"perception_hz": 3.0, "perception_latency_s": 0.356,
                   "timeout_s": min(36_000.0, round(3.0 * length_m / speed + 120.0))},
        "changes": changes,
    }
    if kind == "forest":
        sc["world"].update({
            "terrain": {"kind": "rolling", "amplitude_m": 0.4, "wavelength_m": 20.0,
                        "resolution_m": 0.5},
            "forest": {"density_per_100m2": 2.5, "keep_out_m": 3.5,
                       "trunk_radius_m": [0.12, 0.3], "height_m": [5.0, 12.0]},
            "rocks": {"count": round(_ROCKS_PER_M2 * area), "size_m": [0.3, 0.9],
                      "keep_out_m": 3.0}})
    else:
        sc["lidar"] = {"columns": 512}  # flat_lot's 512 x 10 Hz mode
        sc["world"].update({
            "terrain": {"kind": "flat"},
            "poles": {"count": round(_POLES_PER_M2 * area), "size_m": [0.08, 0.15],
                      "keep_out_m": 3.0},
            # static look-alikes 4 m off the path, one per change, never in the changes' way
            "objects": [{"type": c["type"], "along": [c["along"][0] + 6.0,
                                                      4.0 if i % 2 else -4.0]}
                        for i, c in enumerate(changes) if c["along"][0] + 6.0 < smoothed_m - 2]})
    return sc
