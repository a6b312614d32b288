"""Ray casting against the MuJoCo world: an Embree triangle mirror and MuJoCo's own reference.

:func:`mirror_geoms` triangulates MuJoCo geoms (plane, hfield, sphere, capsule, ellipsoid,
cylinder, box, mesh). Curved primitives are tessellated with ``n`` segments per turn chosen from
the radius so that the sagitta ``r (1 - cos(pi / n))`` stays below ``sagitta_m``, and their
vertices sit on the "mid radius" ``2 r / (1 + cos(pi / n))`` so that the facets straddle the true
surface (error within about +-sagitta/2 instead of 0..-sagitta).

:class:`EmbreeCaster` traces rays through an Embree scene of the static geoms (built once) and,
for each kinematic mover (pedestrian), through a scene of its geoms in the mover's body frame:
each ray is moved into that frame with the mover's exact pose at the ray's own time, so moving
bodies are intersected where they are when the ray fires. :class:`MujocoCaster` does the same with
``mujoco.mj_multiRay`` and is the reference the Embree mirror is tested against.

Frames: everything is world frame unless stated. Distances in metres along unit directions.

Known differences from ``mj_ray`` (none matter for a sensor inside the world): the hfield mirror
is its top surface only (no side walls or base, which a ray from inside the terrain extent
cannot reach before the top); planes and all triangles are two-sided (``mj_ray`` hits a plane
only from its front); curved primitives differ by up to about ``SAGITTA_M / 2`` radially, more
along the ray at grazing incidence. On the forest scenario >= 99.9% of a scan's rays agree
within 1 cm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from sim.world.types import GeomLabels, Mover

PLANE_HALF_EXTENT_M = 1000.0  # an infinite MuJoCo plane (size 0) is mirrored as this big a quad
SAGITTA_M = 0.002  # tessellation sagitta bound for curved primitives
MIN_SEGMENTS = 12
MAX_SEGMENTS = 160
STACK_M = 0.5  # longest cylinder side triangle


class RaycastError(ValueError):
    """Bad input to the ray casters (shapes, unsupported geoms, inconsistent labels)."""


@dataclass
class RayHits:
    """Result of casting N rays.

    distance: (N,) float64 [m] along the unit ray direction, ``inf`` where nothing was hit within
    the range; geom: (N,) int32 MuJoCo geom id, -1 on a miss; normal: (N,3) float32 unit surface
    normal, world frame (zero on a miss; sign as the surface defines it, not flipped to the ray).
    """

    distance: np.ndarray
    geom: np.ndarray
    normal: np.ndarray


@dataclass
class TimeGroups:
    """Rays grouped by firing time: ``times`` (K,) float64 [s] and ``index`` (N,) int in [0, K).

    Lets a caster evaluate each mover's pose K times instead of N times (a LiDAR has K = columns).
    ``origins`` (K,3), if given, promises that every ray of group k starts at ``origins[k]``
    (a LiDAR column), which makes culling rays against movers cheaper.
    """

    times: np.ndarray
    index: np.ndarray
    origins: np.ndarray | None = None

    @classmethod
    def from_times(cls, times: np.ndarray | float, n: int) -> TimeGroups:
        """Group ``times`` (scalar or (n,)) [s]."""
        t = np.asarray(times, dtype=np.float64)
        if t.ndim == 0:
            return cls(t.reshape(1), np.zeros(n, np.intp))
        if t.shape != (n,):
            raise RaycastError(f"times must be a scalar or shape ({n},), got {t.shape}")
        u, inv = np.unique(t, return_inverse=True)
        return cls(u, inv.reshape(-1))


# --------------------------------------------------------------------------- tessellation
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


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (n,3) arrays (elementwise on columns: faster than einsum)."""
    r = a[:, 0] * b[:, 0]
    r += a[:, 1] * b[:, 1]
    r += a[:, 2] * b[:, 2]
    return r


@dataclass
class _Mesh:
    """An Embree scene plus per-triangle data to finish hits in numpy.

    Embree reports only the triangle id (its cheapest query); the distance is then the exact
    ray/plane intersection with that triangle: ``t = (w - o . n) / (d . n)``.
    """

    scene: object
    geom: np.ndarray  # (T+1,) int32 geom id; the last entry (-1) serves primID -1 (miss)
    normal: np.ndarray  # (T+1,3) float32 unit normal; last row zero
    offset: np.ndarray  # (T+1,) float32 plane offset w = n . v0; last entry zero

    @classmethod
    def build(cls, v: np.ndarray, f: np.ndarray, g: np.ndarray) -> _Mesh | None:
        """Embree scene of vertices (V,3) and faces (T,3) owned by geoms g (T,); None if empty."""
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]).astype(np.float64)
        ln = np.linalg.norm(n, axis=1)
        keep = ln > 1e-12  # degenerate triangles have no plane
        f, g, n = f[keep], g[keep], n[keep] / ln[keep, None]
        if not len(f):
            return None
        scene = rtcs.EmbreeScene()
        TriangleMesh(scene, np.ascontiguousarray(v, np.float32), np.ascontiguousarray(f, np.int32))
        w = np.einsum("ij,ij->i", n, v[f[:, 0]].astype(np.float64))
        return cls(scene, np.append(g, -1).astype(np.int32),
                   np.vstack([n, np.zeros((1, 3))]).astype(np.float32),
                   np.append(w, 0.0).astype(np.float32))

    @property
    def triangles(self) -> int:
        """Number of triangles in the scene."""
        return len(self.geom) - 1

    def intersect(self, o: np.ndarray, d: np.ndarray, limit: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest hits of rays o, d (n,3) float32 before ``limit`` (n,) float32.

        Returns (ray indices of hits, distances float32, triangle ids).
        """
        prim = self.scene.run(o, d, dists=limit)
        hit = np.flatnonzero(prim >= 0)
        tri = prim[hit]
        nrm = self.normal[tri]
        t = (self.offset[tri] - np.einsum("ij,ij->i", o[hit], nrm)) / np.einsum(
            "ij,ij->i", d[hit], nrm)
        return hit, t, tri

    def intersect_all(self, o: np.ndarray, d: np.ndarray, limit: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Dense :meth:`intersect`: triangle id (n,) int32 (-1 miss), t (n,) (inf), normal (n,3).

        Row gathers use ``np.take`` (several times faster than fancy indexing on (n,3) arrays).
        """
        prim = self.scene.run(o, d, dists=limit)
        nrm = np.take(self.normal, prim, axis=0)
        num = np.take(self.offset, prim) - _dot3(o, nrm)
        t = np.full(len(prim), np.inf, np.float32)
        np.divide(num, _dot3(d, nrm), out=t, where=prim >= 0)
        return prim, t, nrm


# --------------------------------------------------------------------------- casters
def _check_rays(origins: np.ndarray, dirs: np.ndarray, unit_dirs: bool = False,
                dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
    o = np.ascontiguousarray(origins, dtype=dtype)
    d = np.ascontiguousarray(dirs, dtype=dtype)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise RaycastError(f"origins and dirs must both be (N,3), got {o.shape} and {d.shape}")
    if unit_dirs:  # caller guarantees unit directions (the LiDAR's hot path)
        return o, d
    ln = np.linalg.norm(d, axis=1)
    if np.any(ln < 1e-12) or not np.all(np.isfinite(ln)):
        raise RaycastError("dirs contain zero or non-finite vectors")
    return o, (d / ln[:, None]).astype(dtype)


def _split_geoms(
    model: mujoco.MjModel, labels: GeomLabels, movers: Sequence[Mover],
    geom_ids: Sequence[int] | np.ndarray | None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Static geom ids and per-mover geom ids among the LiDAR-visible geoms."""
    if len(labels.lidar_visible) != model.ngeom:
        raise RaycastError(f"labels cover {len(labels.lidar_visible)} geoms, model has "
                           f"{model.ngeom}")
    ids = (np.flatnonzero(labels.lidar_visible) if geom_ids is None
           else np.asarray(geom_ids, dtype=np.int64))
    mover_sets = [np.intersect1d(np.asarray(m.geom_ids, dtype=np.int64), ids) for m in movers]
    on_mover = np.zeros(model.ngeom, bool)
    for s in mover_sets:
        on_mover[s] = True
    loose = ids[labels.moving[ids] & ~on_mover[ids]]
    if len(loose):
        raise RaycastError(f"geoms {loose.tolist()} are labelled moving but belong to no mover")
    return ids[~on_mover[ids]], mover_sets


def _body_pose(data: mujoco.MjData, body_id: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.xmat[body_id].reshape(3, 3)
    T[:3, 3] = data.xpos[body_id]
    return T


class EmbreeCaster:
    """Embree mirror of the MuJoCo world's LiDAR-visible geoms.

    The static scene holds ``geom_ids`` (default: every ``labels.lidar_visible`` geom) minus the
    movers' geoms, at their pose in ``data`` when the caster is built. Each mover's geoms are
    mirrored in its body frame (from ``data``'s current body and geom poses) and intersected with
    rays moved into that frame by ``mover.pose_at(t)`` at each ray's time.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, labels: GeomLabels,
        movers: Sequence[Mover] = (), geom_ids: Sequence[int] | np.ndarray | None = None,
        sagitta_m: float = SAGITTA_M,
    ) -> None:
        self.model, self.data = model, data
        static_ids, mover_sets = _split_geoms(model, labels, movers, geom_ids)
        self._static = _Mesh.build(*mirror_geoms(model, data, static_ids, sagitta_m=sagitta_m))
        self.triangles = 0 if self._static is None else self._static.triangles
        self._movers: list[tuple[Mover, _Mesh, np.ndarray, float]] = []
        for m, ids in zip(movers, mover_sets, strict=True):
            T_body_world = np.linalg.inv(_body_pose(data, int(m.body_id)))
            mv, mf, mg = mirror_geoms(model, data, ids, T_body_world, sagitta_m=sagitta_m)
            mesh = _Mesh.build(mv, mf, mg) if len(mf) else None
            if mesh is None:
                continue
            centre = 0.5 * (mv.min(0) + mv.max(0)).astype(np.float64)
            radius = float(np.linalg.norm(mv - centre, axis=1).max())
            self._movers.append((m, mesh, centre, radius))
            self.triangles += mesh.triangles

    def cast(
        self, origins: np.ndarray, dirs: np.ndarray, max_range: float,
        times: np.ndarray | float | None = None, groups: TimeGroups | None = None,
        unit_dirs: bool = False,
    ) -> RayHits:
        """Cast N rays: origins (N,3) and dirs (N,3) world frame [m].

        dirs need not be unit unless ``unit_dirs`` promises they are (which skips normalising).
        ``times`` (N,) or scalar [s] (default: ``data.time``), or precomputed ``groups``, set
        where each mover is for each ray. Hits beyond ``max_range`` [m] are misses.
        """
        o, d = _check_rays(origins, dirs, unit_dirs, np.float32)
        n = len(o)
        if groups is None:
            groups = TimeGroups.from_times(self.data.time if times is None else times, n)
        if self._static is not None:
            prim, dist, normal = self._static.intersect_all(o, d,
                                                            np.full(n, max_range, np.float32))
            geom = np.take(self._static.geom, prim)
        else:
            dist = np.full(n, np.inf, np.float32)
            geom = np.full(n, -1, np.int32)
            normal = np.zeros((n, 3), np.float32)
        for mover, mesh, centre, radius in self._movers:
            self._cast_mover(o, d, dist, geom, normal, groups, max_range, mover, mesh, centre,
                             radius)
        return RayHits(dist.astype(np.float64), geom, normal)

    def trace_static(self, origins: np.ndarray, dirs: np.ndarray, max_range: float) -> np.ndarray:
        """Embree traversal of the static scene only: triangle id per ray (N,) int32, -1 miss.

        For benchmarks: the floor under :meth:`cast` (no distances, normals or movers).
        ``origins``/``dirs`` (N,3) float32 C-contiguous, world frame, unit dirs.
        """
        if self._static is None:
            return np.full(len(origins), -1, np.int32)
        return self._static.scene.run(origins, dirs,
                                      dists=np.full(len(origins), max_range, np.float32))

    @staticmethod
    def _cast_mover(o: np.ndarray, d: np.ndarray, dist: np.ndarray, geom: np.ndarray,
                    normal: np.ndarray, groups: TimeGroups, max_range: float, mover: Mover,
                    mesh: _Mesh, centre: np.ndarray, radius: float) -> None:
        """Intersect the rays with one mover (in place: keeps the nearer hit)."""
        T = mover.pose_at(groups.times)  # (K,4,4)
        c_world = T[:, :3, :3] @ centre + T[:, :3, 3]  # (K,3)
        limit = np.minimum(dist, np.float32(max_range))
        if groups.origins is not None:  # cone test: angle to the centre vs angular radius
            u = c_world - groups.origins
            dist_c = np.linalg.norm(u, axis=1)
            inside = dist_c <= radius
            u = (u / np.maximum(dist_c, 1e-9)[:, None]).astype(np.float32)
            cos_a = np.where(inside, -2.0, np.sqrt(np.clip(1 - (radius / np.maximum(
                dist_c, 1e-9)) ** 2, 0, 1))).astype(np.float32)
            cand = np.flatnonzero(_dot3(d, np.take(u, groups.index, axis=0))
                                  >= np.take(cos_a, groups.index))
        else:
            cand = np.flatnonzero(_sphere_hit(o, d, c_world.astype(np.float32)[groups.index],
                                              radius, limit))
        if not len(cand):
            return
        k = groups.index[cand]
        R, p = T[k, :3, :3], T[k, :3, 3]
        lo = np.einsum("nji,nj->ni", R, o[cand] - p).astype(np.float32)  # R^T (o - p)
        ld = np.einsum("nji,nj->ni", R, d[cand]).astype(np.float32)
        hit, t, prim = mesh.intersect(lo, ld, limit[cand])
        closer = t < limit[cand][hit]
        hit, t, prim = hit[closer], t[closer], prim[closer]
        sel = cand[hit]
        dist[sel] = t
        geom[sel] = mesh.geom[prim]
        normal[sel] = np.einsum("nij,nj->ni", R[hit], mesh.normal[prim])


def _sphere_hit(o: np.ndarray, d: np.ndarray, c: np.ndarray, r: float,
                limit: np.ndarray) -> np.ndarray:
    """Boolean mask: ray i (unit d) passes within ``r`` of ``c[i]`` before ``limit[i]``."""
    t = np.clip(np.einsum("ij,ij->i", c - o, d), 0.0, limit)
    closest = o + t[:, None] * d - c
    return np.einsum("ij,ij->i", closest, closest) <= r * r


class MujocoCaster:
    """Reference caster: ``mujoco.mj_multiRay`` on the same geoms as :class:`EmbreeCaster`.

    Geoms outside the set are hidden by temporarily moving them to geom group 1 and casting with
    only group 0 enabled (the set temporarily gets group 0, opaque rgba, no material, since
    ``mj_ray`` skips transparent geoms); movers' geoms are placed at each ray group's time by
    writing ``data.geom_xpos/geom_xmat``. Everything is restored after each cast.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, labels: GeomLabels,
        movers: Sequence[Mover] = (), geom_ids: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        self.model, self.data = model, data
        static_ids, mover_sets = _split_geoms(model, labels, movers, geom_ids)
        self._ids = np.concatenate([static_ids, *mover_sets]).astype(np.int64)
        self._movers = []
        for m, ids in zip(movers, mover_sets, strict=True):
            T_bw = np.linalg.inv(_body_pose(data, int(m.body_id)))
            R_local = np.einsum("ij,gjk->gik", T_bw[:3, :3], data.geom_xmat[ids].reshape(-1, 3, 3))
            p_local = data.geom_xpos[ids] @ T_bw[:3, :3].T + T_bw[:3, 3]
            self._movers.append((m, ids, R_local, p_local))

    def cast(
        self, origins: np.ndarray, dirs: np.ndarray, max_range: float,
        times: np.ndarray | float | None = None, groups: TimeGroups | None = None,
        unit_dirs: bool = False,
    ) -> RayHits:
        """Same contract as :meth:`EmbreeCaster.cast`."""
        o, d = _check_rays(origins, dirs, unit_dirs)
        n = len(o)
        if groups is None:
            groups = TimeGroups.from_times(self.data.time if times is None else times, n)
        m, dt = self.model, self.data
        saved = (m.geom_group.copy(), m.geom_rgba.copy(), m.geom_matid.copy(),
                 dt.geom_xpos.copy(), dt.geom_xmat.copy())
        dist = np.full(n, np.inf)
        geom = np.full(n, -1, np.int32)
        normal = np.zeros((n, 3), np.float64)
        try:
            m.geom_group[:] = 1
            m.geom_group[self._ids] = 0
            m.geom_rgba[self._ids, 3] = 1.0
            m.geom_matid[self._ids] = -1
            group_mask = np.array([1, 0, 0, 0, 0, 0], np.uint8)
            order = np.argsort(groups.index, kind="stable")
            bounds = np.searchsorted(groups.index[order], np.arange(len(groups.times) + 1))
            for k in range(len(groups.times)):
                rays = order[bounds[k]: bounds[k + 1]]
                if not len(rays):
                    continue
                self._place_movers(float(groups.times[k]))
                # one mj_multiRay per distinct origin within this time group
                uo, inv = np.unique(o[rays], axis=0, return_inverse=True)
                for j in range(len(uo)):
                    sel = rays[inv.reshape(-1) == j]
                    self._multiray(uo[j], d[sel], sel, group_mask, max_range, dist, geom, normal)
        finally:
            m.geom_group[:], m.geom_rgba[:], m.geom_matid[:] = saved[0], saved[1], saved[2]
            dt.geom_xpos[:], dt.geom_xmat[:] = saved[3], saved[4]
        return RayHits(dist, geom, normal.astype(np.float32))

    def _place_movers(self, t: float) -> None:
        for mover, ids, R_local, p_local in self._movers:
            T = mover.pose_at(np.array([t]))[0]
            self.data.geom_xmat[ids] = (T[:3, :3] @ R_local).reshape(-1, 9)
            self.data.geom_xpos[ids] = p_local @ T[:3, :3].T + T[:3, 3]

    def _multiray(self, pnt: np.ndarray, vec: np.ndarray, sel: np.ndarray, group_mask: np.ndarray,
                  max_range: float, dist: np.ndarray, geom: np.ndarray,
                  normal: np.ndarray) -> None:
        k = len(sel)
        gid = np.full(k, -1, np.int32)
        dd = np.full(k, -1.0)
        nn = np.zeros(3 * k)
        mujoco.mj_multiRay(self.model, self.data, pnt.astype(np.float64),
                           np.ascontiguousarray(vec, np.float64).reshape(-1), group_mask, 1, -1,
                           gid, dd, nn, k, max_range)
        hit = (gid >= 0) & (dd >= 0) & (dd <= max_range)
        dist[sel[hit]] = dd[hit]
        geom[sel[hit]] = gid[hit]
        normal[sel[hit]] = nn.reshape(k, 3)[hit]


def agreement_mask(a: RayHits, b: RayHits, tol_m: float = 0.01) -> np.ndarray:
    """(N,) bool: both casters miss, or both hit within ``tol_m`` [m] of each other."""
    both_hit = (a.geom >= 0) & (b.geom >= 0)
    ok = (a.geom < 0) & (b.geom < 0)
    ok[both_hit] = np.abs(a.distance[both_hit] - b.distance[both_hit]) <= tol_m
    return ok


def make_caster(
    backend: str, model: mujoco.MjModel, data: mujoco.MjData, labels: GeomLabels,
    movers: Sequence[Mover] = (), geom_ids: Sequence[int] | np.ndarray | None = None,
) -> EmbreeCaster | MujocoCaster:
    """Caster for ``backend`` ("embree" or "mujoco")."""
    try:
        cls = CASTERS[backend]
    except KeyError:
        raise RaycastError(f"unknown ray casting backend {backend!r}; choose one of "
                           f"{sorted(CASTERS)}") from None
    return cls(model, data, labels, movers, geom_ids)


CASTERS: dict[str, type[EmbreeCaster] | type[MujocoCaster]] = {
    "embree": EmbreeCaster,
    "mujoco": MujocoCaster,
}
