"""Safety monitor between the tracker and the wheels: never drive into a known obstacle.

Before each wheel command the monitor sweeps the vehicle footprint (a rectangle, plus
``margin_m``) along the arc the command would drive, over the *stopping distance*

    d_stop(v) = v^2 / (2 a) + v * latency

(``a`` = the braking deceleration the vehicle is assumed to reach, ``latency`` = the time from
this command to the wheels acting on it, *plus one control period*, since the next check comes
one period later), with ``v = max(|v_commanded|, |v_measured|)``. The arc is the *realised*
one: curvature = commanded yaw rate times the yaw-rate ratio the tracker has estimated (a skid
steer turns less than commanded), over ``v``; for a turn-in-place command (``|v| <
min_speed_mps``) the measured motion is checked, since the vehicle coasts on.
Obstacle points are the obstacle memory's, pre-filtered to those within the swept reach of the
robot, then tested against all sampled poses at once (``(S, K)`` arrays).

Decision, from the arc length ``s_hit`` [m] of the first sampled pose whose footprint clearance
drops below ``margin_m`` (and below the current clearance: motion away from, or parallel to, a
point that is already inside the margin is allowed, so the robot can always back off):

* no hit within ``d_stop``: the command passes unchanged (``"ok"``);
* otherwise the largest speed whose stopping distance fits, ``v_safe`` with
  ``d_stop(v_safe) = s_hit``, i.e. ``v_safe = a (sqrt(latency^2 + 2 s_hit / a) - latency)``:
  the command is scaled by ``v_safe / v`` (``v`` and ``omega`` alike, so the checked arc is
  kept; ``"slow"``), or zeroed (``"stop"``: the wheels brake) when ``v_safe < min_speed_mps``
  or the command was a turn in place. Both ask for a replan (``SafetyDecision.replan``).

Release (``release_speed_mps``): after a stop the monitor *holds* it: a moving command passes
only once the same arc is clear for the stopping distance at ``release_speed_mps`` (or the
command's own speed, if higher). Without it, a robot behind a crossing pedestrian creeps
forward, stops again, and so on (one stop onset per creep); with it, it waits until the way is
clear at cruise speed and then goes. A turn in place is judged as before (so the robot can
still turn away while holding) and does not release the hold.

The margin covers what the rectangle and the points leave out: the wheels stand a few cm
beyond the chassis, a cone's base is wider than the surface its LiDAR points lie on, and the
pose estimate has centimetres of error.

With ``a`` and ``latency`` no better than the vehicle's, a point that is in the memory for at
least one stopping time is never hit: the speed is always one from which the vehicle can stop
before reaching it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.errors import PlannerInputError

Action = Literal["ok", "slow", "stop"]
_CHUNK = 8  # poses evaluated per batch in the sweep


def stopping_distance(v: float, decel_mps2: float, latency_s: float) -> float:
    """Distance [m] travelled from speed ``v`` [m/s]: ``v latency + v^2 / (2 decel)``."""
    v = abs(float(v))
    return v * latency_s + v * v / (2.0 * decel_mps2)


def safe_speed(distance_m: float, decel_mps2: float, latency_s: float) -> float:
    """Largest speed [m/s] whose :func:`stopping_distance` is ``distance_m`` (0 if <= 0)."""
    if distance_m <= 0.0:
        return 0.0
    a, lat = decel_mps2, latency_s
    return a * (math.sqrt(lat * lat + 2.0 * distance_m / a) - lat)


@dataclass(frozen=True)
class SafetyDecision:
    """Outcome of one :meth:`SafetyMonitor.check`.

    Attributes:
        v: forward speed to command [m/s].
        omega: yaw rate to command [rad/s].
        action: ``"ok"`` (unchanged), ``"slow"`` (scaled) or ``"stop"`` (zeroed).
        stop_distance_m: stopping distance the sweep covered [m].
        hit_distance_m: arc length to the first footprint-margin violation [m], inf if none.
    """

    v: float
    omega: float
    action: Action
    stop_distance_m: float
    hit_distance_m: float

    @property
    def replan(self) -> bool:
        """The monitor intervened: the plan should be recomputed from the current pose."""
        return self.action != "ok"


class SafetyMonitor:
    """Sweep the footprint over the stopping distance; slow or stop before a known obstacle.

    Args:
        length_m: footprint length along the heading [m].
        width_m: footprint width [m].
        margin_m: clearance [m] the footprint must keep to every obstacle point.
        decel_mps2: braking deceleration assumed [m/s^2] (> 0).
        latency_s: command-to-wheel latency [s] (>= 0).
        min_speed_mps: below this safe speed the monitor stops instead of creeping [m/s].
        step_m: arc-length spacing of the sampled poses [m].
        release_speed_mps: after a stop, a moving command passes only when its arc is clear
            for this speed's stopping distance [m/s] (0: as soon as the command passes).
    """

    def __init__(
        self,
        length_m: float = 1.52,
        width_m: float = 1.38,
        margin_m: float = 0.25,
        decel_mps2: float = 1.0,
        latency_s: float = 0.15,
        min_speed_mps: float = 0.05,
        step_m: float = 0.05,
        release_speed_mps: float = 0.0,
    ) -> None:
        for name, val in (("length_m", length_m), ("width_m", width_m),
                          ("decel_mps2", decel_mps2), ("step_m", step_m)):
            if not (math.isfinite(val) and val > 0):
                raise PlannerInputError(f"{name} must be a finite positive number, got {val}")
        for name, val in (("margin_m", margin_m), ("latency_s", latency_s),
                          ("min_speed_mps", min_speed_mps),
                          ("release_speed_mps", release_speed_mps)):
            if not (math.isfinite(val) and val >= 0):
                raise PlannerInputError(f"{name} must be a finite number >= 0, got {val}")
        self.half_length = 0.5 * float(length_m)
        self.half_width = 0.5 * float(width_m)
        self.margin_m = float(margin_m)
        self.decel_mps2 = float(decel_mps2)
        self.latency_s = float(latency_s)
        self.min_speed_mps = float(min_speed_mps)
        self.step_m = float(step_m)
        self.release_speed_mps = float(release_speed_mps)
        self.holding = False  # the last decision was a stop that has not been released
        self._reach = math.hypot(self.half_length, self.half_width) + self.margin_m

    def stopping_distance(self, v: float) -> float:
        """:func:`stopping_distance` with this monitor's deceleration and latency [m]."""
        return stopping_distance(v, self.decel_mps2, self.latency_s)

    def check(
        self,
        pose: tuple[float, float, float],
        v: float,
        omega: float,
        v_measured: float,
        obstacles_xy: np.ndarray,
        yaw_rate_ratio: float = 1.0,
    ) -> SafetyDecision:
        """Check one command (the monitor holds a stop until it is released: see the module).

        Args:
            pose: ``(x [m], y [m], yaw [rad])``, map frame (the robot's own estimate).
            v: commanded forward speed [m/s].
            omega: commanded yaw rate [rad/s].
            v_measured: measured forward speed [m/s].
            obstacles_xy: ``(K, 2)`` obstacle points, map frame [m] (K may be 0).
            yaw_rate_ratio: realised / commanded yaw rate (the tracker's slip estimate).

        Returns:
            A :class:`SafetyDecision`.
        """
        dec = self._decide(pose, v, omega, v_measured, obstacles_xy, yaw_rate_ratio)
        if dec.action == "stop":
            self.holding = True
            return dec
        if not self.holding or abs(v) < self.min_speed_mps:
            return dec  # not holding; or a turn in place, judged as is (the hold stays)
        v_probe = max(abs(v), self.release_speed_mps)
        probe = self._decide(pose, math.copysign(v_probe, v), omega * v_probe / abs(v),
                             v_measured, obstacles_xy, yaw_rate_ratio)
        if probe.action != "ok":
            return SafetyDecision(0.0, 0.0, "stop", probe.stop_distance_m, probe.hit_distance_m)
        self.holding = False  # released: the way is clear at the release speed
        return dec

    def _decide(
        self,
        pose: tuple[float, float, float],
        v: float,
        omega: float,
        v_measured: float,
        obstacles_xy: np.ndarray,
        yaw_rate_ratio: float,
    ) -> SafetyDecision:
        """One command's decision, without the hold (see :meth:`check`)."""
        speed = max(abs(v), abs(v_measured))
        d_stop = self.stopping_distance(speed)
        obs = np.asarray(obstacles_xy, dtype=np.float64).reshape(-1, 2)
        if obs.shape[0] == 0:
            return SafetyDecision(v, omega, "ok", d_stop, math.inf)
        x, y, yaw = (float(c) for c in pose)
        if speed < 1e-3:
            # standing: a turn on the spot sweeps the footprint's corners too
            if omega == 0.0 or self._can_turn(x, y, yaw, omega * max(yaw_rate_ratio, 1.0),
                                              self._near(x, y, obs, self._reach)):
                return SafetyDecision(v, omega, "ok", d_stop, math.inf)
            return SafetyDecision(0.0, 0.0, "stop", d_stop, 0.0)
        # the motion to check: the commanded one, or the measured one while the command is a
        # turn in place (a skid steer coasts on for a while)
        creeping = abs(v) < self.min_speed_mps
        direction = math.copysign(1.0, v_measured if creeping else v)
        curvature = omega * yaw_rate_ratio / speed
        # only points the sweep can reach: a box around the swept arc, in the vehicle frame
        reach = self._reach + self.step_m
        c, sn = math.cos(yaw), math.sin(yaw)
        dx, dy = obs[:, 0] - x, obs[:, 1] - y
        fwd = direction * (c * dx + sn * dy)
        side = -sn * dx + c * dy
        k_max = max(1.5 * abs(curvature), abs(curvature))
        bend = min(k_max * d_stop * d_stop / 2.0, d_stop)  # the arcs' lateral offset
        near = (fwd >= -reach) & (fwd <= d_stop + reach) & (np.abs(side) <= reach + bend)
        obs = obs[near]
        if obs.shape[0] == 0:
            return SafetyDecision(v, omega, "ok", d_stop, math.inf)
        # the realised arc is uncertain (a skid steer's yaw response lags and slips): sweep the
        # straight line, the estimated arc and one half again as curved; the first hit counts
        curvatures = {0.0, curvature, math.copysign(min(1.5 * abs(curvature),
                                                        abs(omega) / speed), curvature)}
        s_hit = min(self._first_hit(x, y, yaw, direction, k, d_stop, obs) for k in curvatures)
        if not math.isfinite(s_hit):
            return SafetyDecision(v, omega, "ok", d_stop, s_hit)
        v_safe = safe_speed(s_hit, self.decel_mps2, self.latency_s)
        if v_safe < self.min_speed_mps or creeping:
            # standing, the robot may still turn on the spot towards its path if that keeps the
            # margin (or does not bring a point already inside it closer): no deadlock
            w = omega if abs(v_measured) < self.min_speed_mps and self._can_turn(
                x, y, yaw, omega * max(yaw_rate_ratio, 1.0), obs) else 0.0
            return SafetyDecision(0.0, w, "stop", d_stop, s_hit)
        if v_safe >= abs(v):
            return SafetyDecision(v, omega, "ok", d_stop, s_hit)
        k = v_safe / abs(v)
        return SafetyDecision(v * k, omega * k, "slow", d_stop, s_hit)

    def _clearance(self, px: np.ndarray, py: np.ndarray, th: np.ndarray,
                   obs: np.ndarray) -> np.ndarray:
        """``(S,)`` signed distance [m] from the footprint at each pose to the nearest point."""
        c, sn = np.cos(th)[:, None], np.sin(th)[:, None]
        dx = obs[None, :, 0] - px[:, None]
        dy = obs[None, :, 1] - py[:, None]
        lx = np.abs(c * dx + sn * dy) - self.half_length  # (S, K) outside distances per axis
        ly = np.abs(-sn * dx + c * dy) - self.half_width
        # signed: a point inside the rectangle is at minus its depth (moving deeper is closer)
        out = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
        out = np.where((lx < 0.0) & (ly < 0.0), np.maximum(lx, ly), out)
        return out.min(axis=1)

    @staticmethod
    def _near(x: float, y: float, obs: np.ndarray, reach: float) -> np.ndarray:
        """The points within ``reach`` [m] of (x, y) in both axes."""
        return obs[(np.abs(obs[:, 0] - x) <= reach) & (np.abs(obs[:, 1] - y) <= reach)]

    def _can_turn(self, x: float, y: float, yaw: float, yaw_rate: float,
                  obs: np.ndarray) -> bool:
        """True if turning on the spot at ``yaw_rate`` [rad/s] over the latency keeps clear.

        The turn swept: ``|yaw_rate| latency + 0.05`` rad, sampled every 0.02 rad at most (a
        corner 1.03 m out moves 2 cm between samples).
        """
        if yaw_rate == 0.0:
            return False
        if obs.shape[0] == 0:
            return True
        angle = abs(yaw_rate) * self.latency_s + 0.05
        n = max(int(math.ceil(angle / 0.02)), 5) + 1
        th = yaw + math.copysign(1.0, yaw_rate) * np.linspace(0.0, angle, n)
        clear = self._clearance(np.full(n, x), np.full(n, y), th, obs)
        return bool(np.all((clear[1:] >= self.margin_m) | (clear[1:] >= clear[0] - 1e-3)))

    def _first_hit(
        self,
        x: float,
        y: float,
        yaw: float,
        direction: float,
        curvature: float,
        d_stop: float,
        obs: np.ndarray,
    ) -> float:
        """Arc length [m] of the first sampled pose that violates the margin, inf if none."""
        # arc-length step, and at most 0.02 rad of rotation per step (the corners sweep too)
        step = min(self.step_m, 0.02 / abs(curvature)) if curvature else self.step_m
        n = int(math.ceil(d_stop / step))
        s = np.linspace(0.0, n * step, n + 1)  # s[0] = 0: the current pose
        ds = direction * s
        th = yaw + curvature * ds
        if abs(curvature) < 1e-9:
            px = x + ds * math.cos(yaw)
            py = y + ds * math.sin(yaw)
        else:
            px = x + (np.sin(th) - math.sin(yaw)) / curvature
            py = y - (np.cos(th) - math.cos(yaw)) / curvature
        px, py = np.broadcast_to(px, s.shape), np.broadcast_to(py, s.shape)
        clear0 = None
        for lo in range(0, n + 1, _CHUNK):  # near poses first: a hit ends the sweep early
            clear = self._clearance(px[lo:lo + _CHUNK], py[lo:lo + _CHUNK],
                                    th[lo:lo + _CHUNK], obs)
            if clear0 is None:
                clear0 = float(clear[0])
            bad = (clear < self.margin_m) & (clear < clear0 - 1e-3)
            idx = np.flatnonzero(bad)
            if idx.size:
                # the violation starts somewhere after the last good sample: count from it
                return float(s[lo + idx[0] - 1])
        return math.inf
