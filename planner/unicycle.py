"""Kinematic unicycle harness: proves the planner and tracker before the simulator uses them.

State ``(x, y, yaw)`` in the map frame [m, m, rad]. Commands ``(v, omega)`` [m/s, rad/s] are
integrated exactly (arc motion) over each step. ``yaw_rate_ratio`` < 1 models skid-steer yaw
slip: only that fraction of the commanded yaw rate is realised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.errors import PlannerInputError


@dataclass
class Unicycle:
    """Kinematic unicycle with optional yaw slip.

    Attributes:
        x, y: position, map frame [m].
        yaw: heading [rad].
        yaw_rate_ratio: realised / commanded yaw rate (1 = ideal unicycle).
        v: last applied forward speed [m/s].
        t: simulated time [s].
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    yaw_rate_ratio: float = 1.0
    v: float = 0.0
    t: float = 0.0
    history: list[tuple[float, float, float]] = field(default_factory=list)

    def step(self, v: float, omega: float, dt: float) -> None:
        """Advance by ``dt`` [s] under command ``(v [m/s], omega [rad/s])``."""
        if not (math.isfinite(v) and math.isfinite(omega) and dt > 0):
            raise PlannerInputError(f"bad unicycle step v={v} omega={omega} dt={dt}")
        w = omega * self.yaw_rate_ratio
        if abs(w) < 1e-9:
            self.x += v * dt * math.cos(self.yaw)
            self.y += v * dt * math.sin(self.yaw)
        else:
            r = v / w
            y1 = self.yaw + w * dt
            self.x += r * (math.sin(y1) - math.sin(self.yaw))
            self.y -= r * (math.cos(y1) - math.cos(self.yaw))
        self.yaw = (self.yaw + w * dt + math.pi) % (2 * math.pi) - math.pi
        self.v = v
        self.t += dt
        self.history.append((self.x, self.y, self.yaw))

    @property
    def pose(self) -> tuple[float, float, float]:
        """``(x [m], y [m], yaw [rad])``."""
        return self.x, self.y, self.yaw

    def trajectory(self) -> np.ndarray:
        """``(T, 3)`` float64 of (x, y, yaw) after every step."""
        return np.asarray(self.history, dtype=np.float64).reshape(-1, 3)


def drive(
    tracker: object,
    robot: Unicycle,
    dt: float = 0.05,
    t_max: float = 120.0,
    goal_tol: float = 0.3,
) -> np.ndarray:
    """Run a tracker on the unicycle until it stops at the path end or ``t_max`` [s].

    Args:
        tracker: a :class:`~planner.tracker.PathTracker`.
        robot: the unicycle, modified in place.
        dt: control and integration step [s].
        t_max: time limit [s].
        goal_tol: stop once within this distance [m] of the path end and commanded v = 0.

    Returns:
        ``(T, 3)`` trajectory (x, y, yaw).
    """
    n = int(round(t_max / dt))
    for _ in range(n):
        v, om = tracker.command(robot.x, robot.y, robot.yaw, robot.v, t=robot.t)  # type: ignore[attr-defined]
        if v == 0.0 and om == 0.0 and tracker.at_goal(robot.x, robot.y, goal_tol):  # type: ignore[attr-defined]
            break
        robot.step(v, om, dt)
    return robot.trajectory()
