"""Path tracker: wheel-level (v, omega) commands that follow a planned path.

Control law (documented choice: a Frenet-frame path-following law, not pure pursuit, so that
curves are followed without the corner cutting of a lookahead point). In the path's
curvilinear frame let ``q`` be the lateral error [m] (left positive), ``e`` the heading error
``yaw - heading(p)`` [rad] and ``kappa`` the path curvature [1/m]. Samson's unicycle law

    omega = v kappa cos(e) / (1 - kappa q) - k_q v q sinc(e) - k_e max(v, v_turn) e

makes ``q`` and ``e`` decay (exponentially for constant ``v``) while the curvature feedforward
removes the steady-state error on curves.

Skid-steer yaw slip: a skid-steer realises only a fraction ``r`` of the commanded yaw rate
(~0.3-0.4 in the MuJoCo Warthog). The pose feedback above already corrects any slip; when the
caller passes the time stamp ``t`` the tracker also estimates ``r`` online (measured yaw rate /
commanded yaw rate, low-pass filtered, only while turning) and divides its yaw-rate command by
it, so the curvature feedforward is realised too. ``yaw_rate_ratio`` sets the initial value
(1.0 = a kinematic unicycle).

Speed: the target speed, capped by ``max_omega_share * max_omega * ratio / |kappa|`` and by the
lateral acceleration limit at each point of the preview ahead, relaxed by the distance to it
(``sqrt(v_kappa^2 + 2 a d)``: slow down in time for a curve, not long before it), and by a
braking profile ``sqrt(2 a (d - tol))`` to the end of the path, so the robot stops at the path
end (e.g. a stop point before an obstacle).

Clearance: with a path's clearance profile (:meth:`PathTracker.set_clearance`: distance [m] of
each path point to the nearest known obstacle), the speed at a point of clearance ``c`` is at
most ``v_near + (target - v_near) clip((c - c_slow) / gap, 0, 1)`` (``c_slow`` =
``slow_clearance_m``, the planner's inflation; ``gap`` = ``near_gap_m``), braked to in time
over the preview like the curve limit: a slalom between cones is driven at ``v_near``, from
which the safety monitor's stopping distance is short, rather than at cruise speed into its
stop.
"""

from __future__ import annotations

import math

import numpy as np

from planner.curvilinear import CurvilinearFrame
from planner.errors import PlannerInputError


def _wrap(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class PathTracker:
    """Follow a path with a unicycle / skid-steer vehicle.

    Args:
        path_xy: ``(N, 2)`` float, map frame [m], N >= 2 distinct points.
        target_speed: cruise speed [m/s].
        max_speed: hard limit on ``|v|`` [m/s].
        max_omega: hard limit on ``|omega|`` [rad/s].
        k_lateral: lateral error gain ``k_q`` [1/m^2].
        k_heading: heading error gain ``k_e`` [1/m].
        max_accel: braking deceleration used for the stop profile [m/s^2].
        max_lat_accel: lateral acceleration limit for slowing in curves [m/s^2].
        max_omega_share: share of ``max_omega`` the curvature feedforward may use, the rest
            is kept for feedback.
        preview_m: distance ahead [m] over which the curvature limits the speed (braking at
            ``max_accel`` in time for it).
        stop_tol_m: the robot stops this far before the path end [m].
        yaw_rate_ratio: initial realised / commanded yaw rate ratio (1 = no slip).
        adapt_slip: estimate the ratio online when ``command`` receives ``t``.
        v_turn: speed floor [m/s] in the heading term so that the robot can turn when slow.
        control_dt: fixed call period [s]; when ``command`` gets no ``t``, an internal clock
            advancing by this much per call stands in for it (so the slip estimate still runs).
        near_speed: speed [m/s] at clearance ``slow_clearance_m`` or less (see the module).
        slow_clearance_m: clearance [m] at or below which the speed is ``near_speed``.
        near_gap_m: clearance above ``slow_clearance_m`` [m] from which the full speed holds.
    """

    def __init__(
        self,
        path_xy: np.ndarray,
        target_speed: float = 1.0,
        max_speed: float = 1.5,
        max_omega: float = 0.85,
        k_lateral: float = 1.0,
        k_heading: float = 1.8,
        max_accel: float = 0.5,
        max_lat_accel: float = 0.5,
        max_omega_share: float = 0.7,
        preview_m: float = 3.0,
        stop_tol_m: float = 0.05,
        yaw_rate_ratio: float = 1.0,
        adapt_slip: bool = True,
        v_turn: float = 0.3,
        control_dt: float | None = None,
        near_speed: float = 0.5,
        slow_clearance_m: float = 1.23,
        near_gap_m: float = 0.8,
    ) -> None:
        for name, val in (
            ("target_speed", target_speed),
            ("max_speed", max_speed),
            ("max_omega", max_omega),
            ("max_accel", max_accel),
            ("max_lat_accel", max_lat_accel),
        ):
            if not (math.isfinite(val) and val > 0):
                raise PlannerInputError(f"{name} must be a finite positive number, got {val}")
        if not 0.05 <= yaw_rate_ratio <= 1.5:
            raise PlannerInputError(f"yaw_rate_ratio must be in [0.05, 1.5], got {yaw_rate_ratio}")
        self.target_speed = float(target_speed)
        self.max_speed = float(max_speed)
        self.max_omega = float(max_omega)
        self.k_lateral = float(k_lateral)
        self.k_heading = float(k_heading)
        self.max_accel = float(max_accel)
        self.max_lat_accel = float(max_lat_accel)
        self.max_omega_share = float(max_omega_share)
        self.preview_m = float(preview_m)
        self.stop_tol_m = float(stop_tol_m)
        self.adapt_slip = bool(adapt_slip)
        self.v_turn = float(v_turn)
        self.yaw_rate_ratio = float(yaw_rate_ratio)
        if control_dt is not None and not (math.isfinite(control_dt) and control_dt > 0):
            raise PlannerInputError(f"control_dt must be a positive number, got {control_dt}")
        self.control_dt = control_dt
        self.near_speed = float(near_speed)
        self.slow_clearance_m = float(slow_clearance_m)
        self.near_gap_m = max(float(near_gap_m), 1e-6)
        self._clock = 0.0
        self._last: tuple[float, float, float] | None = None  # (t, yaw, omega_commanded)
        self.lateral_error: float = 0.0  # [m] last q
        self.heading_error: float = 0.0  # [rad] last e
        self.set_path(path_xy)

    # -- path -------------------------------------------------------------------------------
    def set_path(self, path_xy: np.ndarray) -> None:
        """Replace the path (``(N, 2)`` map frame [m]); progress is re-found on the next command.

        The clearance profile is dropped (:meth:`set_clearance` gives the new path's).
        """
        self._clear: np.ndarray | None = None
        self.frame = CurvilinearFrame(path_xy)
        self.path_xy: np.ndarray = self.frame.points
        self.progress_s: float = 0.0  # [m] arc length of the robot's projection
        self._have_progress = False

    def set_clearance(self, clearance_m: np.ndarray | None) -> None:
        """Set the current path's clearance profile (None: no clearance speed limit).

        ``clearance_m``: ``(N,)`` distance [m] of each point of :attr:`path_xy` to the nearest
        known obstacle.
        """
        if clearance_m is None:
            self._clear = None
            return
        c = np.asarray(clearance_m, dtype=np.float64).ravel()
        if c.shape[0] != self.path_xy.shape[0] or not np.all(c >= 0.0):
            raise PlannerInputError(f"clearance_m must be one value >= 0 per path point "
                                    f"({self.path_xy.shape[0]}), got shape {c.shape}")
        self._clear = c

    def at_goal(self, x: float, y: float, tol: float = 1.0) -> bool:
        """True if (x, y) [m, map frame] is within ``tol`` [m] of the path's last point."""
        end = self.path_xy[-1]
        return bool(math.hypot(x - end[0], y - end[1]) <= tol)

    @property
    def remaining_m(self) -> float:
        """Arc length [m] left to the path end from the robot's last projection."""
        return max(self.frame.length - self.progress_s, 0.0)

    # -- control ----------------------------------------------------------------------------
    def command(
        self, x: float, y: float, yaw: float, v_measured: float, t: float | None = None
    ) -> tuple[float, float]:
        """One control step.

        Args:
            x: robot position x, map frame [m].
            y: robot position y, map frame [m].
            yaw: robot heading, map frame [rad].
            v_measured: measured forward speed [m/s] (used for the curvature terms).
            t: time stamp [s]; optional, enables the online yaw-slip estimate (see also
                ``control_dt``).

        Returns:
            ``(v, omega)``: forward speed [m/s] and yaw rate [rad/s] commands, within
            ``max_speed`` and ``max_omega``; ``(0, 0)`` once the path end is reached.
        """
        vals = (x, y, yaw, v_measured)
        if not all(math.isfinite(float(a)) for a in vals):
            raise PlannerInputError(f"robot state must be finite, got {vals}")
        if t is None and self.control_dt is not None:
            self._clock += self.control_dt
            t = self._clock
        hint = self.progress_s if self._have_progress else None
        p, q = self.frame.to_pq(
            np.array([[x, y]]), p_hint=hint, search_back_m=2.0, search_ahead_m=5.0
        )[0]
        self.progress_s = float(min(max(p, 0.0), self.frame.length))
        self._have_progress = True
        self._update_slip(yaw, t)

        e = _wrap(yaw - float(self.frame.heading_at(p)))
        self.lateral_error, self.heading_error = float(q), e
        remaining = self.frame.length - p
        if remaining <= self.stop_tol_m:
            self._last = (t, yaw, 0.0) if t is not None else None
            return 0.0, 0.0

        # speed: target, curvature ahead (braking in time for it), braking to the path end,
        # heading alignment
        v = min(self.target_speed, self.max_speed, self._curve_speed(p), self._clear_speed(p))
        v = min(v, math.sqrt(2.0 * self.max_accel * max(remaining - self.stop_tol_m, 0.0)))
        v *= max(math.cos(e), 0.0) ** 2  # turn towards the path first when badly misaligned
        v_fb = max(abs(v_measured), 0.5 * v)

        kappa = float(self._curvature(np.array([p]))[0])
        denom = max(1.0 - kappa * q, 0.2)
        sinc = math.sin(e) / e if abs(e) > 1e-6 else 1.0
        omega = (
            v_fb * kappa * math.cos(e) / denom
            - self.k_lateral * v_fb * q * sinc
            - self.k_heading * max(v_fb, self.v_turn) * e
        )
        omega /= self.yaw_rate_ratio
        if abs(omega) > self.max_omega:
            # keep the commanded curvature by slowing down, then clip
            if abs(v) > 1e-9:
                v *= max(self.max_omega / abs(omega), 0.3)
            omega = math.copysign(self.max_omega, omega)
        v = float(np.clip(v, -self.max_speed, self.max_speed))
        if t is not None:
            self._last = (float(t), float(yaw), float(omega))
        return v, float(omega)

    def _curve_speed(self, p: float) -> float:
        """Speed [m/s] from which the curves within ``preview_m`` ahead can be reached in time.

        At each preview point at distance d with curvature k the speed may be at most
        ``v_k = min(share * max_omega * ratio / |k|, sqrt(max_lat_accel / |k|))`` (the realised
        yaw-rate limit: commands are divided by the slip ratio; the lateral acceleration);
        the robot only has to be slow enough now to brake to it: ``sqrt(v_k^2 + 2 a d)``.
        """
        d = np.linspace(0.0, self.preview_m, 13)
        k = np.maximum(np.abs(self._curvature(p + d)), 1e-6)
        v_k = np.minimum(
            self.max_omega_share * self.max_omega * min(self.yaw_rate_ratio, 1.0) / k,
            np.sqrt(self.max_lat_accel / k),
        )
        return float(np.min(np.sqrt(v_k * v_k + 2.0 * self.max_accel * d)))

    def clearance_speed(self, c: np.ndarray | float) -> np.ndarray:
        """Speed limit [m/s] at clearance ``c`` [m] (see the module)."""
        top = min(self.target_speed, self.max_speed)
        low = min(self.near_speed, top)
        u = np.clip((np.asarray(c, dtype=np.float64) - self.slow_clearance_m) / self.near_gap_m,
                    0.0, 1.0)
        return low + (top - low) * u

    def _clear_speed(self, p: float) -> float:
        """Speed [m/s] from which the clearance limits within ``preview_m`` can be braked to."""
        if self._clear is None:
            return math.inf
        s, c = self.frame.s, self._clear
        d = np.linspace(0.0, self.preview_m, 13)
        v_c = self.clearance_speed(np.interp(p + d, s, c))
        return float(np.min(np.sqrt(v_c * v_c + 2.0 * self.max_accel * d)))

    def _curvature(self, p: np.ndarray) -> np.ndarray:
        """Curvature [1/m] at arc lengths p, from the heading change over +-0.5 m.

        Robust to short segments and polyline corners (a planned path's vertices), which a
        per-vertex estimate turns into spikes.
        """
        half = min(0.5, 0.5 * self.frame.length)
        lo = np.clip(p - half, 0.0, self.frame.length)
        hi = np.clip(p + half, 0.0, self.frame.length)
        dh = np.asarray(self.frame.heading_at(hi)) - np.asarray(self.frame.heading_at(lo))
        dh = (dh + np.pi) % (2.0 * np.pi) - np.pi
        return dh / np.maximum(hi - lo, 1e-6)

    def _update_slip(self, yaw: float, t: float | None) -> None:
        """Low-pass estimate of realised / commanded yaw rate from consecutive calls."""
        if t is None or not self.adapt_slip:
            self._last = None
            return
        if self._last is None:
            return
        t0, yaw0, om0 = self._last
        dt = float(t) - t0
        if dt <= 1e-4 or dt > 1.0 or abs(om0) < 0.15:
            return  # too short, a gap, or not turning enough to tell
        measured = _wrap(yaw - yaw0) / dt
        ratio = measured / om0
        if 0.05 <= ratio <= 1.5:
            self.yaw_rate_ratio += 0.2 * (ratio - self.yaw_rate_ratio)
