"""Triangle mirrors of MuJoCo geoms: plane, hfield, sphere, capsule, ellipsoid, cylinder, box, mesh.

Curved primitives are tessellated with ``n`` segments per turn chosen from the radius so that the
sagitta ``r (1 - cos(pi / n))`` stays below ``sagitta_m``, and their vertices sit on the "mid
radius" ``2 r / (1 + cos(pi / n))`` so that the facets straddle the true surface (error within
about +-sagitta/2 instead of 0..-sagitta). The hfield mirror is its top surface only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from sim.sensors.raycast.rays import RaycastError

PLANE_HALF_EXTENT_M = 1000.0  # an infinite MuJoCo plane (size 0) is mirrored as this big a quad
SAGITTA_M = 0.002  # tessellation sagitta bound for curved primitives
MIN_SEGMENTS = 12
MAX_SEGMENTS = 160
STACK_M = 0.5  # longest cylinder side triangle


def segments_for_radius(radius_m: float, sagitta_m: float = SAGITTA_M) -> int:
    """Segments per full turn so that the sagitta ``r (1 - cos(pi/n))`` <= ``sagitta_m``."""
    if radius_m <= sagitta_m:
        return MIN_SEGMENTS
    n = math.ceil(math.pi / math.acos(1.0 - sagitta_m / radius_m))
    return int(min(max(n, MIN_SEGMENTS), MAX_SEGMENTS))


def _box_mesh(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sx, sy, sz = half
    v = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    # vertex index = 4*ix + 2*iy + iz; two outward-wound triangles per face
    f = np.array([
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # -x, +x
        [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # -y, +y
        [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # -z, +z
    ])
    return v, f


def _grid_faces(rows: int, cols: int, wrap: bool) -> np.ndarray:
    """Two triangles per quad of a (rows, cols) vertex grid; ``wrap`` closes the columns."""
    ccount = cols if wrap else cols - 1
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(ccount), indexing="ij")
    c1 = (c + 1) % cols
    v00, v01 = r * cols + c, r * cols + c1
    v10, v11 = (r + 1) * cols + c, (r + 1) * cols + c1
    f = np.stack([np.stack([v00, v10, v11], -1), np.stack([v00, v11, v01], -1)], 2)
    return f.reshape(-1, 3)


def _round_mesh(radii: np.ndarray, half_length: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """UV sphere/ellipsoid (``half_length`` 0) or capsule (hemispheres shifted by +-half_length).

    ``radii`` (3,) semi-axes [m]; ``n`` segments per turn. Vertices on the mid radius.
    """
    n_lat = max(n // 4, 2) * 2  # even: the equator is a ring
    lat = np.linspace(np.pi / 2, -np.pi / 2, n_lat + 1)[1:-1]  # ring latitudes, poles apart
    lon = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    k = 2.0 / (1.0 + math.cos(math.pi / n) ** 2)
    if half_length > 0:  # capsule: the equator ring appears twice (top and bottom of the side)
        eq = n_lat // 2 - 1
        lat = np.concatenate([lat[: eq + 1], lat[eq:]])
        shift = np.concatenate([np.full(eq + 1, half_length), np.full(len(lat) - eq - 1,
                                                                       -half_length)])
    else:
        shift = np.zeros(len(lat))
    cl, sl = np.cos(lat)[:, None], np.sin(lat)[:, None]
    ring = np.stack([cl * np.cos(lon), cl * np.sin(lon), np.broadcast_to(sl, (len(lat), n))], -1)
    ring = ring * radii * k
    ring[..., 2] += shift[:, None]
    top = np.array([[0.0, 0.0, radii[2] * k + half_length]])
    bot = np.array([[0.0, 0.0, -radii[2] * k - half_length]])
    v = np.vstack([top, ring.reshape(-1, 3), bot])
    body = _grid_faces(len(lat), n, wrap=True) + 1
    j = np.arange(n)
    cap_t = np.stack([np.zeros(n, int), 1 + j, 1 + (j + 1) % n], -1)
    last = 1 + (len(lat) - 1) * n
    cap_b = np.stack([np.full(n, len(v) - 1), last + (j + 1) % n, last + j], -1)
    return v, np.vstack([cap_t, body, cap_b])


def _cylinder_mesh(radius: float, half_length: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed cylinder along z, side cut into stacks of at most ``STACK_M``.

    Short stacks keep long thin side triangles from bloating the BVH boxes.
    """
    k = 2.0 / (1.0 + math.cos(math.pi / n))
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    rim = np.stack([radius * k * np.cos(a), radius * k * np.sin(a)], -1)
    stacks = max(1, math.ceil(2 * half_length / STACK_M))
    z = np.linspace(half_length, -half_length, stacks + 1)
    rings = np.concatenate([np.column_stack([rim, np.full(n, zi)]) for zi in z])
    v = np.vstack([rings, [[0, 0, half_length], [0, 0, -half_length]]])
    side = _grid_faces(stacks + 1, n, wrap=True)
    j = np.arange(n)
    last = stacks * n
    cap_t = np.stack([np.full(n, len(v) - 2), j, (j + 1) % n], -1)
    cap_b = np.stack([np.full(n, len(v) - 1), last + (j + 1) % n, last + j], -1)
    return v, np.vstack([side, cap_t, cap_b])


def _hfield_mesh(model: mujoco.MjModel, hid: int) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's hfield top surface: x over columns, y over rows, z = data * size[2].

    Each cell is split along its (r, c)-(r+1, c+1) diagonal, as ``mj_rayHfield`` does.
    """
    nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
    sx, sy, sz, _base = model.hfield_size[hid]
    adr = int(model.hfield_adr[hid])
    h = model.hfield_data[adr: adr + nrow * ncol].astype(np.float64).reshape(nrow, ncol) * sz
    x = np.linspace(-sx, sx, ncol)
    y = np.linspace(-sy, sy, nrow)
    xx, yy = np.meshgrid(x, y)
    v = np.stack([xx, yy, h], -1).reshape(-1, 3)
    return v, _grid_faces(nrow, ncol, wrap=False)[:, [0, 2, 1]]  # wound for +z normals


def geom_local_mesh(
    model: mujoco.MjModel, gid: int, sagitta_m: float = SAGITTA_M,
    plane_half_extent_m: float = PLANE_HALF_EXTENT_M,
) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of geom ``gid`` in its own frame: vertices (V,3) float64 [m], faces (T,3) int."""
    gtype = int(model.geom_type[gid])
    size = model.geom_size[gid].astype(np.float64)
    G = mujoco.mjtGeom
    if gtype == G.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else plane_half_extent_m
        hy = size[1] if size[1] > 0 else plane_half_extent_m
        v = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return v, np.array([[0, 1, 2], [0, 2, 3]])
    if gtype == G.mjGEOM_HFIELD:
        return _hfield_mesh(model, int(model.geom_dataid[gid]))
    if gtype == G.mjGEOM_SPHERE:
        return _round_mesh(np.full(3, size[0]), 0.0, segments_for_radius(size[0], sagitta_m))
    if gtype == G.mjGEOM_ELLIPSOID:
        return _round_mesh(size[:3], 0.0, segments_for_radius(float(size[:3].max()), sagitta_m))
    if gtype == G.mjGEOM_CAPSULE:
        n = segments_for_radius(size[0], sagitta_m)
        return _round_mesh(np.full(3, size[0]), float(size[1]), n)
    if gtype == G.mjGEOM_CYLINDER:
        return _cylinder_mesh(float(size[0]), float(size[1]),
                              segments_for_radius(size[0], sagitta_m))
    if gtype == G.mjGEOM_BOX:
        return _box_mesh(size[:3])
    if gtype == G.mjGEOM_MESH:
        mid = int(model.geom_dataid[gid])
        va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return (model.mesh_vert[va: va + vn].astype(np.float64),
                model.mesh_face[fa: fa + fn].astype(np.int64))
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, gid) or f"#{gid}"
    raise RaycastError(f"geom {name}: unsupported geom type {gtype} for ray casting")


def _geom_pose(data: mujoco.MjData, gid: int) -> tuple[np.ndarray, np.ndarray]:
    return data.geom_xmat[gid].reshape(3, 3).copy(), data.geom_xpos[gid].copy()


def mirror_geoms(
    model: mujoco.MjModel, data: mujoco.MjData, geom_ids: Sequence[int] | np.ndarray,
    T_frame_world: np.ndarray | None = None, sagitta_m: float = SAGITTA_M,
    plane_half_extent_m: float = PLANE_HALF_EXTENT_M,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate geoms at their current pose in ``data`` (run ``mj_kinematics`` first).

    Returns vertices (V,3) float32 [m] in world frame (or in frame F if ``T_frame_world`` (4,4),
    mapping world to F, is given), triangles (T,3) int32, tri_geom (T,) int32 geom id per triangle.
    """
    verts, tris, owner = [], [], []
    offset = 0
    A = np.eye(4) if T_frame_world is None else np.asarray(T_frame_world, dtype=np.float64)
    if A.shape != (4, 4):
        raise RaycastError(f"T_frame_world must be (4,4), got {A.shape}")
    for gid in np.asarray(geom_ids, dtype=np.int64):
        v, f = geom_local_mesh(model, int(gid), sagitta_m, plane_half_extent_m)
        R, p = _geom_pose(data, int(gid))
        w = v @ R.T + p
        verts.append(w @ A[:3, :3].T + A[:3, 3])
        tris.append(f + offset)
        owner.append(np.full(len(f), gid, np.int32))
        offset += len(v)
    if not verts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32)
    return (np.vstack(verts).astype(np.float32), np.vstack(tris).astype(np.int32),
            np.concatenate(owner))
