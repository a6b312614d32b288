"""Top-down RGB picture of a repeat run (numpy + OpenCV, no matplotlib): the env's rgb_array.

World frame, x right and y up in the picture. The static layer (the footprint of every static
geom, the teach path, the corridor edges) is drawn once per world; each frame adds the driven
trail, the current plan, pedestrians, LiDAR returns, detected changes, the vehicle footprint and
a text line. Colours are RGB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:  # annotations only: importing these here would import mujoco with sim.viz
    import mujoco

    from sim.loop.session import RepeatSession, StepInfo
    from sim.sensors.lidar import Scan
    from sim.world.types import GeomLabels

BACKGROUND = (38, 44, 38)
STATIC_OBJECT = (120, 120, 110)
TREE = (46, 110, 52)
CHANGE = (235, 120, 30)  # repeat-only objects (ground truth)
TEACH_PATH = (80, 160, 255)
CORRIDOR = (60, 90, 140)
SCAN = (200, 200, 200)
DETECTED = (255, 40, 200)  # LaserSAM's changed points
ROBOT = (255, 230, 60)
TRAIL = (250, 250, 140)  # where the vehicle has driven
PLAN = (90, 230, 120)  # the planner's current path
TEXT = (240, 240, 240)


@dataclass(frozen=True)
class ViewBox:
    """A square world window mapped onto ``size`` x ``size`` pixels.

    ``x0, y0``: world coordinates [m] of the picture's left/bottom edge; ``scale`` [px/m].
    Pixel (u, v) of world (x, y): ``u = (x - x0) * scale``, ``v = size - 1 - (y - y0) * scale``.
    """

    x0: float
    y0: float
    scale: float
    size: int

    @classmethod
    def around(cls, xy: np.ndarray, size: int, margin_m: float = 8.0) -> ViewBox:
        """The smallest square window holding the points ``xy`` (N,2) [m] plus ``margin_m``."""
        lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
        side = float(max(hi - lo))
        centre = (lo + hi) / 2
        return cls(
            float(centre[0] - side / 2), float(centre[1] - side / 2), (size - 1) / side, size
        )

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """World xy (N,2) [m] -> pixel (N,2) float64 ``(u, v)`` (column, row)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = (xy[:, 0] - self.x0) * self.scale
        v = (self.size - 1) - (xy[:, 1] - self.y0) * self.scale
        return np.stack([u, v], axis=1)


def _ipx(view: ViewBox, xy: np.ndarray) -> np.ndarray:
    return np.round(view.to_pixels(xy)).astype(np.int32)


def offset_polyline(xy: np.ndarray, q: float) -> np.ndarray:
    """The polyline ``xy`` (N,2) shifted by ``q`` [m] along its left normal (N,2)."""
    d = np.gradient(xy, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return xy + q * n


def footprint_corners(
    pose2d: tuple[float, float, float], length_m: float, width_m: float
) -> np.ndarray:
    """World corners (4,2) [m] of a ``length_m`` x ``width_m`` box centred at ``(x, y)``, yawed."""
    x, y, yaw = pose2d
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length_m / 2, width_m / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    return local @ np.array([[c, s], [-s, c]]) + (x, y)


class TopDownRenderer:
    """Draws frames of one world. Static layer built at construction.

    Args:
        route_xy: (N,2) teach path, world [m].
        polygons: footprints of static objects, each (M,2) world xy [m] (filled).
        polygon_colours: one RGB colour per polygon.
        discs: (K,3) round footprints ``[x, y, r]`` [m] (filled).
        disc_colours: one RGB colour per disc.
        corridor_half_width_m: corridor edges drawn at this lateral offset (0: none).
        size: picture side [px].
    """

    def __init__(
        self,
        route_xy: np.ndarray,
        polygons: list[np.ndarray],
        polygon_colours: list[tuple[int, int, int]],
        discs: np.ndarray,
        disc_colours: list[tuple[int, int, int]],
        corridor_half_width_m: float,
        size: int = 512,
    ) -> None:
        route_xy = np.asarray(route_xy, dtype=np.float64)
        if route_xy.ndim != 2 or route_xy.shape[1] != 2 or len(route_xy) < 2:
            raise ValueError(f"route_xy must have shape (N>=2, 2), got {route_xy.shape}")
        discs = np.asarray(discs, dtype=np.float64).reshape(-1, 3)
        if len(polygons) != len(polygon_colours) or len(discs) != len(disc_colours):
            raise ValueError(
                "need one colour per shape: got "
                f"{len(polygons)} polygons / {len(polygon_colours)} colours, "
                f"{len(discs)} discs / {len(disc_colours)} colours"
            )
        self.view = ViewBox.around(route_xy, size)
        img = np.empty((size, size, 3), np.uint8)
        img[:] = BACKGROUND
        for poly, colour in zip(polygons, polygon_colours, strict=True):
            cv2.fillPoly(img, [_ipx(self.view, poly)], colour, cv2.LINE_AA)
        for (x, y, r), colour in zip(discs, disc_colours, strict=True):
            c = tuple(int(v) for v in _ipx(self.view, np.array([x, y]))[0])
            cv2.circle(img, c, max(1, int(round(r * self.view.scale))), colour, -1, cv2.LINE_AA)
        if corridor_half_width_m > 0:
            for q in (-corridor_half_width_m, corridor_half_width_m):
                edge = _ipx(self.view, offset_polyline(route_xy, q))
                cv2.polylines(img, [edge], False, CORRIDOR, 1, cv2.LINE_AA)
        cv2.polylines(img, [_ipx(self.view, route_xy)], False, TEACH_PATH, 2, cv2.LINE_AA)
        self.background = img

    def draw(
        self,
        robot_pose2d: tuple[float, float, float],
        footprint_lw: tuple[float, float],
        scan_xy: np.ndarray | None = None,
        detected_xy: np.ndarray | None = None,
        movers_xy: np.ndarray | None = None,
        text: str = "",
        trail_xy: np.ndarray | None = None,
        plan_xy: np.ndarray | None = None,
    ) -> np.ndarray:
        """One frame: (size, size, 3) uint8 RGB, a fresh array.

        Args:
            robot_pose2d: vehicle ``(x, y, yaw)`` world [m, m, rad].
            footprint_lw: vehicle (length, width) [m].
            scan_xy: (M,2) LiDAR returns in world xy [m] (None: none).
            detected_xy: (K,2) detected changed points, world xy [m].
            movers_xy: (P,2) pedestrian positions, world xy [m].
            text: one status line drawn top left.
            trail_xy: (T,2) positions driven so far, world xy [m].
            plan_xy: (L,2) the planner's current path, world xy [m].
        """
        img = self.background.copy()
        size = self.view.size
        for line, colour in ((plan_xy, PLAN), (trail_xy, TRAIL)):
            if line is not None and len(line) >= 2:
                cv2.polylines(img, [_ipx(self.view, line)], False, colour, 1, cv2.LINE_AA)
        if movers_xy is not None and len(movers_xy):
            r = max(2, int(round(0.3 * self.view.scale)))
            for c in _ipx(self.view, movers_xy):
                cv2.circle(img, (int(c[0]), int(c[1])), r, CHANGE, -1, cv2.LINE_AA)
        for pts, colour in ((scan_xy, SCAN), (detected_xy, DETECTED)):
            if pts is None or len(pts) == 0:
                continue
            uv = _ipx(self.view, pts)
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < size) & (uv[:, 1] >= 0) & (uv[:, 1] < size)
            uv = uv[ok]
            img[uv[:, 1], uv[:, 0]] = colour
            if colour == DETECTED:  # make detections stand out: 3x3 blobs
                for du in (-1, 0, 1):
                    for dv in (-1, 0, 1):
                        u = np.clip(uv[:, 0] + du, 0, size - 1)
                        v = np.clip(uv[:, 1] + dv, 0, size - 1)
                        img[v, u] = colour
        corners = _ipx(self.view, footprint_corners(robot_pose2d, *footprint_lw))
        cv2.fillPoly(img, [corners], ROBOT, cv2.LINE_AA)
        x, y, yaw = robot_pose2d
        nose = np.array(
            [[x, y], [x + footprint_lw[0] * math.cos(yaw), y + footprint_lw[0] * math.sin(yaw)]]
        )
        a, b = _ipx(self.view, nose)
        cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), ROBOT, 1, cv2.LINE_AA)
        if text:
            cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, TEXT, 1, cv2.LINE_AA)
        return img


# --------------------------------------------------------------------------- session glue
def static_footprints(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    labels: GeomLabels,
    skip_classes: tuple[str, ...] = ("none", "ground", "vehicle", "pedestrian"),
) -> tuple[list[np.ndarray], list[tuple[int, int, int]], np.ndarray, list[tuple[int, int, int]]]:
    """Top-down footprints of a MuJoCo world's static, labelled geoms.

    Boxes give the convex hull of their 8 corners projected on xy (exact for any rotation);
    spheres, cylinders, capsules and ellipsoids a disc of radius ``size[0]`` (exact for upright
    ones). Moving geoms and the classes in ``skip_classes`` are left out.

    Returns:
        (polygons, polygon_colours, discs (K,3) ``[x, y, r]``, disc_colours), world frame [m].
    """
    import mujoco  # here, not at the top: `import sim.viz.topdown` stays free of mujoco

    from sim.world.types import CLASS_NAMES

    polys: list[np.ndarray] = []
    poly_c: list[tuple[int, int, int]] = []
    discs: list[tuple[float, float, float]] = []
    disc_c: list[tuple[int, int, int]] = []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    box, plane, hfield = (
        int(mujoco.mjtGeom.mjGEOM_BOX),
        int(mujoco.mjtGeom.mjGEOM_PLANE),
        int(mujoco.mjtGeom.mjGEOM_HFIELD),
    )
    for g in range(model.ngeom):
        cls = CLASS_NAMES[int(labels.cls[g])] if labels.cls[g] < len(CLASS_NAMES) else "none"
        gtype = int(model.geom_type[g])
        if cls in skip_classes or labels.moving[g] or gtype in (plane, hfield):
            continue
        colour = CHANGE if labels.changed[g] else (TREE if cls == "tree" else STATIC_OBJECT)
        pos = np.array(data.geom_xpos[g], dtype=np.float64)
        size = np.array(model.geom_size[g], dtype=np.float64)
        if gtype == box:
            R = np.array(data.geom_xmat[g], dtype=np.float64).reshape(3, 3)
            corners = (signs * size) @ R.T + pos
            hull = cv2.convexHull(corners[:, :2].astype(np.float32)).reshape(-1, 2)
            polys.append(hull.astype(np.float64))
            poly_c.append(colour)
        else:
            discs.append((float(pos[0]), float(pos[1]), float(size[0])))
            disc_c.append(colour)
    return polys, poly_c, np.array(discs, dtype=np.float64).reshape(-1, 3), disc_c


def renderer_for_session(session: RepeatSession, size: int) -> TopDownRenderer:
    """Build the static layer for a :class:`sim.loop.session.RepeatSession`'s world."""
    world = session.world
    polys, poly_c, discs, disc_c = static_footprints(world.model, world.data, world.info.labels)
    return TopDownRenderer(
        route_xy=session.frame.points,
        polygons=polys,
        polygon_colours=poly_c,
        discs=discs,
        disc_colours=disc_c,
        corridor_half_width_m=float(session.scenario.planner.q_max_m),
        size=size,
    )


def scan_points_world(scan: Scan | None, mount_height_m: float, min_height_m: float = 0.25,
                      max_points: int = 20000) -> np.ndarray:
    """A scan's returns in world xy (M,2) [m], ground returns dropped, evenly subsampled.

    Points are placed with the scan's end pose (motion distortion within the 0.1 s is ignored:
    a picture). A return counts as ground when it lies below ``min_height_m`` above the ground
    under the sensor: the sensor's world z minus ``mount_height_m`` (its height on the vehicle).
    """
    if scan is None or len(scan.xyz) == 0:
        return np.zeros((0, 2))
    T = np.asarray(scan.T_world_sensor_end, dtype=np.float64)
    pts = np.asarray(scan.xyz, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
    ground_z = T[2, 3] - mount_height_m
    pts = pts[pts[:, 2] > ground_z + min_height_m]
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(np.int64)]
    return pts[:, :2]


def draw_session(
    renderer: TopDownRenderer,
    session: RepeatSession,
    info: StepInfo,
    detected_xy: np.ndarray,
    trail_xy: np.ndarray | None = None,
) -> np.ndarray:
    """One frame of a running session: (size, size, 3) uint8. ``trail_xy``: (T,2) driven."""
    veh = session.scenario.vehicle
    t = float(info.time)
    movers = session.world.info.movers
    movers_xy = (
        np.array([m.pose_at(np.array([t]))[0, :2, 3] for m in movers]).reshape(-1, 2)
        if movers
        else None
    )
    text = f"t {t:5.1f} s  p {float(info.p):5.1f} m  collisions {int(info.collisions)}"
    return renderer.draw(
        tuple(float(v) for v in info.pose2d),
        (veh.length_m, veh.width_m),
        scan_points_world(session.last_scan, float(session.teach.T_vehicle_sensor[2, 3])),
        detected_xy,
        movers_xy,
        text,
        trail_xy=trail_xy,
        plan_xy=None if session.plan is None else np.asarray(session.plan.path_xy),
    )
