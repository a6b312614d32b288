"""Scenario factories shared by the tests (a module, not conftest: several conftest.py exist)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tomli_w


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


BOX_CHANGE = {"type": "box", "scale": 2.0, "along": [10.0, 0.0]}


def boxes_scenario_dict(name: str, *, beams: int = 32, columns: int = 256,
                        changes: bool = True) -> dict:
    """A 12 m straight route past a taught box; with ``changes`` a new box (2x) 10 m along.

    The open-loop evaluation's small scene (Table I, sensitivity sweeps, outside detectors).
    """
    return {
        "name": name,
        "seed": 5,
        "world": {"extent_m": [40.0, 20.0], "objects": [{"type": "box", "along": [9.0, 4.0]}]},
        "route": {"waypoints": [[-6.0, 0.0], [6.0, 0.0]]},
        "lidar": {"beams": beams, "columns": columns},
        "teach": {"keyframe_spacing_m": 1.0, "submap_neighbours": 1, "submap_voxel_m": 0.2},
        "changes": [dict(BOX_CHANGE)] if changes else [],
    }


def write_scenario(path: Path, data: dict) -> Path:
    """Write a scenario dict to ``path`` as TOML; return the path."""
    path.write_text(tomli_w.dumps(data))
    return path


def tiny_scenario_toml(**sections: object) -> str:
    """:func:`tiny_scenario_dict` as scenario-file text; ``sections`` replace top-level keys."""
    return tomli_w.dumps({**tiny_scenario_dict(), **sections})


def write_tiny_scenario(path: Path, **sections: object) -> Path:
    """Write :func:`tiny_scenario_toml` to ``path`` (a ``.toml`` file); return the path."""
    return write_scenario(path, {**tiny_scenario_dict(), **sections})


class LinearMover:
    """Mocap body translating at constant velocity from x0 [m] (world), as a Mover."""

    def __init__(self, body_id: int, geom_ids: np.ndarray, x0: np.ndarray, v: np.ndarray):
        self.body_id, self.geom_ids, self.x0, self.v = body_id, geom_ids, x0, v

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, np.float64))
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, 3] = self.x0 + t[:, None] * self.v
        return T


def blocked_metrics(scenario: str, seed: int | None) -> dict:
    """A complete metrics dict of a run that stops before a blocked corridor (no goal)."""
    return {"scenario": scenario, "seed": seed, "complete": True, "success": False,
            "reached_goal": False, "end_reason": "blocked", "collisions": 0,
            "changes": {"total": 0, "avoided": 0, "passed": 0, "per_change": []},
            "perception": {"iou": None, "precision": None, "recall": None,
                           "corridor": {"iou": None, "precision": None, "recall": None}},
            "false_evasions": 0, "evasions": 0, "evasion_change_distance_m": [],
            "max_lateral_deviation_m": 0.1, "stops": 1, "sim_time_s": 30.0,
            "min_clearance_m": None}


def default_sigint() -> None:
    """``preexec_fn`` of a CLI subprocess that a test interrupts: SIGINT at its default.

    A child inherits an ignored SIGINT (a test process or its runner may ignore it), and
    Python then installs no ``KeyboardInterrupt`` handler: the Ctrl-C the test sends would be
    lost. As a user's terminal does, the child starts with the default.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
