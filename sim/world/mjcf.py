"""MJCF text of the world: number formatting, labelled geoms, the vehicle body, the document.

:class:`MjcfBuilder` hands out instance ids and records the ground-truth label of every geom it
writes, in writing order; the world builder turns those labels into per-geom-id arrays once
MuJoCo has compiled the text.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.config import Scenario, VehicleConfig
from sim.geometry import constants as C
from sim.geometry.vehicle import wheel_centre_z
from sim.world.types import InstanceInfo

VEHICLE_INSTANCE = 1  # instance id of the vehicle (its struts are the only visible parts)


class WorldBuildError(ValueError):
    """The scenario cannot be turned into a world (reported as a ScenarioError by the CLI)."""


def fmt(v: float) -> str:
    """A number as MJCF text (6 significant digits)."""
    return f"{v:.6g}"


def vec(v: tuple[float, ...] | np.ndarray) -> str:
    """A vector as space-separated MJCF text."""
    return " ".join(fmt(float(a)) for a in v)


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """MuJoCo quaternion (w, x, y, z) of a rotation by ``yaw`` [rad] about +z."""
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


def _rotz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class GeomLabel:
    """Ground truth of one named geom (see :class:`sim.world.types.GeomLabels`)."""

    name: str
    instance: int
    cls: str
    changed: bool
    retro: bool = False
    visible: bool = True
    moving: bool = False


class MjcfBuilder:
    """Accumulates the label of every named geom and the instance table."""

    def __init__(self) -> None:
        self.labels: list[GeomLabel] = []
        self.instances: list[InstanceInfo] = []
        self.next_instance = VEHICLE_INSTANCE + 1

    def new_instance(self, cls: str, name: str, changed: bool, xy: np.ndarray, r: float,
                     **extra: float | bool) -> int:
        """Register an object instance (footprint centre ``xy`` world [m], radius ``r``).

        ``extra``: the :class:`InstanceInfo` fields height_m, removed, drivable.
        """
        iid = self.next_instance
        self.next_instance += 1
        self.instances.append(
            InstanceInfo(iid, cls, name, changed, (float(xy[0]), float(xy[1])), float(r),
                         **extra)  # type: ignore[arg-type]
        )
        return iid

    def geom(self, label: GeomLabel, kind: str, size: tuple[float, ...], pos: np.ndarray,
             quat: tuple[float, ...] | None = None, contype: int = C.BIT_STATIC,
             conaffinity: int = C.BIT_STATIC, extra: str = "") -> str:
        """One ``<geom>`` element; records ``label``."""
        self.labels.append(label)
        q = f' quat="{vec(quat)}"' if quat is not None else ""
        rgba = "1 0.45 0 1" if label.cls == "cone" else "0.6 0.6 0.6 1"
        return (f'<geom name="{label.name}" type="{kind}" size="{vec(size)}" pos="{vec(pos)}"{q}'
                f' contype="{contype}" conaffinity="{conaffinity}" condim="{C.CONDIM}"'
                f' rgba="{rgba}"{extra}/>')

    def parts(self, parts: tuple[C.Part, ...], prefix: str, iid: int, cls: str, changed: bool,
              origin: np.ndarray, yaw: float, scale: float, world_frame: bool = True,
              contype: int = C.BIT_STATIC, conaffinity: int = C.BIT_STATIC,
              moving: bool = False, visible: bool = True) -> list[str]:
        """Geoms of a part list placed at ``origin`` (3,) with ``yaw``; body frame if not world.

        ``visible`` False: the LiDAR does not see the geoms (a removed object).
        """
        R = _rotz(yaw) if world_frame else np.eye(3)
        out = []
        for k, p in enumerate(parts):
            pos = (origin if world_frame else np.zeros(3)) + R @ (np.asarray(p.pos) * scale)
            q = np.zeros(4)
            if p.quat is not None:
                q[:] = p.quat
            else:
                mujoco.mju_euler2Quat(q, np.asarray(p.euler, dtype=np.float64), "xyz")
            qz = np.asarray(yaw_quat(yaw if world_frame else 0.0))
            qq = np.zeros(4)
            mujoco.mju_mulQuat(qq, qz, q)
            label = GeomLabel(f"{prefix}_{k}", iid, cls, changed, retro=p.retro, moving=moving,
                              visible=visible)
            size = tuple(v * scale for v in p.size)
            out.append(self.geom(label, p.kind, size, pos, tuple(qq), contype, conaffinity))
        return out


def vehicle_body(b: MjcfBuilder, v: VehicleConfig, start: np.ndarray, yaw: float,
                 quat: tuple[float, float, float, float] | None = None) -> str:
    """The vehicle's ``<body>`` at ``start`` (3,) world [m] heading ``yaw`` [rad].

    ``quat``: its orientation (w, x, y, z) instead of the level heading ``yaw`` (a start on a
    slope, :func:`sim.world.build.start_pose`).

    Chassis box, LiDAR site and housing, optional mast struts (the only LiDAR-visible vehicle
    geoms), and four wheels, each on a sprung slide joint under a driven hinge.
    """
    lab = _vehicle_label
    top = v.height_m - 0.15
    half_w = (v.track_width_m - C.WHEEL_WIDTH_M) / 2 - 0.02
    chassis_mass = v.mass_kg - 4 * C.WHEEL_MASS_KG
    if chassis_mass <= 0:
        raise WorldBuildError(f"vehicle.mass_kg {v.mass_kg} is below the wheels' mass")
    half_h = (top - C.CHASSIS_BOTTOM_M) / 2
    lines = [
        f'<body name="{C.VEHICLE_BODY}" pos="{vec(start)}" '
        f'quat="{vec(yaw_quat(yaw) if quat is None else quat)}">',
        f'<freejoint name="{C.VEHICLE_JOINT}"/>',
        b.geom(lab("chassis"), "box", (v.length_m / 2, half_w, half_h),
               np.array([0.0, 0.0, C.CHASSIS_BOTTOM_M + half_h]), contype=C.BIT_VEHICLE,
               conaffinity=C.BIT_VEHICLE, extra=f' mass="{fmt(chassis_mass)}"'),
        f'<site name="{C.LIDAR_SITE}" pos="0 0 {fmt(v.lidar_mount_z_m)}" size="0.02"/>',
        b.geom(lab("lidar_housing"), "cylinder", (C.LIDAR_HOUSING_RADIUS_M,
               C.LIDAR_HOUSING_HALF_M), np.array([0.0, 0.0, v.lidar_mount_z_m]), contype=0,
               conaffinity=0, extra=' mass="0.5"'),
    ]
    if v.struts:
        z0, z1 = top, v.lidar_mount_z_m + 0.08
        for k, (dx, dy) in enumerate(C.STRUT_OFFSETS_XY):
            lines.append(b.geom(lab(f"{C.STRUT_PREFIX}_{k}", True), "cylinder",
                                (C.STRUT_RADIUS_M, (z1 - z0) / 2),
                                np.array([dx, dy, (z0 + z1) / 2]), contype=0, conaffinity=0,
                                extra=' mass="0.3"'))
        lines.append(b.geom(lab("strut_bar", True), "box", (0.02, 0.12, 0.015),
                            np.array([C.STRUT_OFFSETS_XY[0][0], 0.0, z1]), contype=0,
                            conaffinity=0, extra=' mass="0.2"'))
    lines += _wheels(b, v, chassis_mass)
    lines.append("</body>")
    return "\n".join(lines)


def _vehicle_label(name: str, visible: bool = False) -> GeomLabel:
    return GeomLabel(name, VEHICLE_INSTANCE, "vehicle", False, visible=visible)


def _wheels(b: MjcfBuilder, v: VehicleConfig, chassis_mass: float) -> list[str]:
    r = v.wheel_radius_m
    # Suspension: a vertical spring per wheel shares the load between the four wheels on
    # uneven ground (a rigid 4-wheel body rests on 3); springref cancels the static sag.
    k = C.SUSPENSION_STIFFNESS_NPM
    sag = chassis_mass * 9.81 / 4 / k
    damp = 2 * C.SUSPENSION_DAMPING_RATIO * np.sqrt(k * chassis_mass / 4)
    lines: list[str] = []
    for name in C.WHEEL_NAMES:
        x = v.wheelbase_m / 2 * (1 if name[-2] == "f" else -1)
        y = v.track_width_m / 2 * (1 if name[-1] == "l" else -1)
        lines += [
            f'<body name="{name}" pos="{fmt(x)} {fmt(y)} {fmt(wheel_centre_z(v))}">',
            f'<joint name="{name}_susp" type="slide" axis="0 0 1" stiffness="{fmt(k)}"'
            f' damping="{fmt(damp)}" springref="{fmt(-sag)}" range="-0.08 0.08" limited="true"/>',
            f'<joint name="{name}_joint" type="hinge" axis="0 1 0" damping="0.5"'
            f' armature="0.05"/>',
            b.geom(_vehicle_label(name), "cylinder", (r, C.WHEEL_WIDTH_M / 2), np.zeros(3),
                   quat=(0.7071068, 0.7071068, 0.0, 0.0), contype=C.BIT_VEHICLE,
                   conaffinity=C.BIT_VEHICLE,
                   extra=f' mass="{fmt(C.WHEEL_MASS_KG)}" friction="{vec(C.WHEEL_FRICTION)}"'),
            "</body>",
        ]
    return lines


def document(sc: Scenario, assets: str, static: list[str], vehicle: str,
             changes: list[str]) -> str:
    """The whole MJCF document: options, assets, world body (static, vehicle, changes), motors."""
    torque = sc.vehicle.wheel_torque_limit_nm
    return "\n".join([
        '<mujoco model="lasersam_world">',
        f'<option timestep="{fmt(1.0 / sc.repeat.physics_hz)}" integrator="implicitfast"/>',
        f'<default><geom solref="{vec(C.CONTACT_SOLREF)}"/></default>',
        assets,
        "<worldbody>",
        *static,
        vehicle,
        *changes,
        "</worldbody>",
        "<actuator>",
        *(f'<velocity name="act_{w}" joint="{w}_joint" kv="{fmt(C.WHEEL_KV)}" forcelimited="true"'
          f' forcerange="{fmt(-torque)} {fmt(torque)}"/>' for w in C.WHEEL_NAMES),
        "</actuator>",
        "</mujoco>",
    ])
