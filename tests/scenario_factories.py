"""Scenario factories shared by the tests (a module, not conftest: several conftest.py exist)."""

from __future__ import annotations


def tiny_scenario_dict() -> dict:
    """A 6 m straight route on a small flat lot, a cone change, a 16 x 64 LiDAR."""
    return {
        "name": "tiny",
        "seed": 3,
        "world": {"extent_m": [30.0, 20.0],
                  "objects": [{"type": "cone", "along": [3.0, 3.0]}]},
        "route": {"waypoints": [[-4.0, 0.0], [2.0, 0.0]]},
        "lidar": {"beams": 16, "columns": 64},
        "teach": {"keyframe_spacing_m": 1.0, "submap_neighbours": 1, "submap_voxel_m": 0.2},
        "changes": [{"type": "cone", "along": [4.0, 0.3]}],
    }
