"""Kinematic unicycle harness: proves the planner and tracker before the simulator uses them.

State ``(x, y, yaw)`` in the map frame [m, m, rad]. Commands ``(v, omega)`` [m/s, rad/s] are
integrated exactly (arc motion) over each step. ``yaw_rate_ratio`` < 1 models skid-steer yaw
slip: only that fraction of the commanded yaw rate is realised. Optionally, ``delay_s`` holds
each command back before it acts and ``max_accel`` limits the rate of change of the speed
(both 0 / None by default: an ideal unicycle), so that braking can be tested.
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
        delay_s: command latency [s]: a command acts this long after it is given.
        max_accel: limit on ``|dv/dt|`` [m/s^2]; None: speed changes at once.
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    yaw_rate_ratio: float = 1.0
    v: float = 0.0
    t: float = 0.0
    delay_s: float = 0.0
    max_accel: float | None = None
    history: list[tuple[float, float, float]] = field(default_factory=list)
    _queue: list[tuple[float, float, float]] = field(default_factory=list, repr=False)

    def step(self, v: float, omega: float, dt: float) -> None:
        """Advance by ``dt`` [s] under command ``(v [m/s], omega [rad/s])``."""
        if not (math.isfinite(v) and math.isfinite(omega) and dt > 0):
            raise PlannerInputError(f"bad unicycle step v={v} omega={omega} dt={dt}")
        if self.delay_s > 0.0 or self.max_accel is not None:
            v, omega = self._actuate(v, omega, dt)
        else:
            self.v = v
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
        self.t += dt
        self.history.append((self.x, self.y, self.yaw))

    def _actuate(self, v: float, omega: float, dt: float) -> tuple[float, float]:
        """Delay the command, limit the speed change; the step's mean (v, omega)."""
        self._queue.append((self.t + self.delay_s, v, omega))
        while len(self._queue) > 1 and self._queue[1][0] <= self.t + 1e-9:
            self._queue.pop(0)
        t_act, v_cmd, om_cmd = self._queue[0]
        if t_act > self.t + 1e-9:  # nothing acts yet: keep the current speed, no turn
            v_cmd, om_cmd = self.v, 0.0
        v0 = self.v
        v1 = v_cmd
        if self.max_accel is not None:
            dv = self.max_accel * dt
            v1 = min(max(v_cmd, v0 - dv), v0 + dv)
        self.v = v1
        v_mean = 0.5 * (v0 + v1)
        # keep the commanded curvature while the speed ramps
        om = om_cmd * (v_mean / v_cmd) if abs(v_cmd) > 1e-9 else om_cmd
        return v_mean, om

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
