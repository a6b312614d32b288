"""The LiDAR's ray engine: an Embree scene mirroring the MuJoCo world's visible geoms.

:class:`EmbreeCaster` traces rays through an Embree scene of the static geoms (built once) and,
for each kinematic mover (pedestrian), through a scene of its geoms in the mover's body frame:
each ray is moved into that frame with the mover's exact pose at the ray's own time, so moving
bodies are intersected where they are when the ray fires. The static part runs in fixed chunks
on a thread pool (:mod:`sim.sensors.raycast.parallel`); movers (few candidate rays) run after.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numba
import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from sim.sensors.raycast.parallel import ChunkRunner
from sim.sensors.raycast.rays import RayHits, TimeGroups, body_pose, check_rays, split_geoms
from sim.sensors.raycast.tessellate import SAGITTA_M, mirror_geoms
from sim.world.types import GeomLabels, Mover

# make_rays(chunk, origins, dirs): fill origins/dirs (n,3) float32 (world frame, unit dirs) of
# the rays in ``chunk`` of the batch; called from the worker threads.
RayMaker = Callable[[slice, np.ndarray, np.ndarray], None]
# make_scene(v, f): traversal scene of vertices (V,3) float32 and faces (T,3) int32
SceneMaker = Callable[[np.ndarray, np.ndarray], object]
# widening of the cone that pre-selects rays for the exact mover sphere test: covers the
# spread of a group's ray origins (a LiDAR column: one origin) and float32 rounding
CONE_MARGIN_M = 0.05


def embree_scene(v: np.ndarray, f: np.ndarray) -> object:
    """Scene (embreex) of vertices (V,3) float32 and faces (T,3) int32 (one ray per call)."""
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, v, f)
    return scene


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
    # (T+1,8) float32 rows (nx, ny, nz, w, geom as int32 bits, pad): one 32-byte gather per
    # ray instead of three (about 5x faster on a 400k-triangle scene)
    table: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.table = np.zeros((len(self.geom), 8), np.float32)
        self.table[:, :3] = self.normal
        self.table[:, 3] = self.offset
        self.table[:, 4] = self.geom.view(np.float32)

    @classmethod
    def build(cls, v: np.ndarray, f: np.ndarray, g: np.ndarray,
              make_scene: SceneMaker | None = None) -> _Mesh | None:
        """Scene of vertices (V,3) and faces (T,3) owned by geoms g (T,); None if empty.

        ``make_scene(v, f)`` (default :func:`embree_scene`) builds the traversal scene of the
        non-degenerate faces: an object whose ``run(o, d, dists=limit)`` returns the nearest
        face id per ray (int32, -1 on a miss or beyond ``limit``).
        """
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]).astype(np.float64)
        ln = np.linalg.norm(n, axis=1)
        keep = ln > 1e-12  # degenerate triangles have no plane
        f, g, n = f[keep], g[keep], n[keep] / ln[keep, None]
        if not len(f):
            return None
        scene = (make_scene or embree_scene)(np.ascontiguousarray(v, np.float32),
                                             np.ascontiguousarray(f, np.int32))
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

    def intersect_into(self, o: np.ndarray, d: np.ndarray, max_range: float, dist: np.ndarray,
                       geom: np.ndarray, normal: np.ndarray) -> None:
        """Dense :meth:`intersect` of rays o, d (n,3) float32 into preallocated outputs.

        dist (n,) float32 must hold ``inf`` (kept on a miss); geom (n,) int32 gets -1 on a miss,
        normal (n,3) float32 zero. The miss id -1 gathers the table's last row.
        """
        self.finish_into(self.scene.run(o, d, dists=np.full(len(o), max_range, np.float32)),
                         o, d, dist, geom, normal)

    def finish_into(self, prim: np.ndarray, o: np.ndarray, d: np.ndarray, dist: np.ndarray,
                    geom: np.ndarray, normal: np.ndarray) -> None:
        """Distances, geoms and normals of rays o, d (n,3) from their face ids prim (n,) int32.

        Outputs as in :meth:`intersect_into`.
        """
        _finish(self.table, self.table.view(np.int32), prim, o, d, dist, geom, normal)


@numba.njit(cache=True, nogil=True, error_model="numpy")  # x / 0 is inf or nan, as numpy's
def _finish(table, table_i32, prim, o, d, dist, geom, normal):  # pragma: no cover (compiled)
    """:meth:`_Mesh.finish_into` in one compiled pass (it releases the GIL).

    Per ray: the table row of its face (a miss, -1, wraps to the zero last row), then the
    float32 operations of the numpy expressions it replaced, in their order
    (``t = (w - ((o0 n0 + o1 n1) + o2 n2)) / ((d0 n0 + d1 n1) + d2 n2)``, hits only), so the
    hits are the same bit for bit.
    """
    rows = table.shape[0]
    for i in range(prim.shape[0]):
        p = prim[i]
        r = p if p >= 0 else p + rows  # numpy's mode="wrap" for the miss id
        n0, n1, n2 = table[r, 0], table[r, 1], table[r, 2]
        normal[i, 0], normal[i, 1], normal[i, 2] = n0, n1, n2
        if p >= 0:
            num = table[r, 3] - (o[i, 0] * n0 + o[i, 1] * n1 + o[i, 2] * n2)
            dist[i] = num / (d[i, 0] * n0 + d[i, 1] * n1 + d[i, 2] * n2)
        geom[i] = table_i32[r, 4]


class EmbreeCaster:
    """Embree mirror of the MuJoCo world's LiDAR-visible geoms.

    The static scene holds ``geom_ids`` (default: every ``labels.lidar_visible`` geom) minus the
    movers' geoms, at their pose in ``data`` when the caster is built. Each mover's geoms are
    mirrored in its body frame (from ``data``'s current body and geom poses) and intersected with
    rays moved into that frame by ``mover.pose_at(t)`` at each ray's time. ``threads`` (default
    :func:`~sim.sensors.raycast.parallel.default_threads`) trace the static scene in parallel;
    results do not depend on it.
    """

    # traversal scenes (subclasses swap the engine); with ``batch_static`` the static scene is
    # traversed in one call over the whole batch (an engine with its own threads) between the
    # chunked ray generation and the chunked finishing
    _make_static_scene: SceneMaker = staticmethod(embree_scene)
    _make_mover_scene: SceneMaker = staticmethod(embree_scene)
    batch_static = False

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, labels: GeomLabels,
        movers: Sequence[Mover] = (), geom_ids: Sequence[int] | np.ndarray | None = None,
        sagitta_m: float = SAGITTA_M, threads: int | None = None,
    ) -> None:
        self.model, self.data = model, data
        self.runner = ChunkRunner(threads)  # also used by callers for per-ray work
        static_ids, mover_sets = split_geoms(model, labels, movers, geom_ids)
        self._static = _Mesh.build(*mirror_geoms(model, data, static_ids, sagitta_m=sagitta_m),
                                   make_scene=self._make_static_scene)
        self.triangles = 0 if self._static is None else self._static.triangles
        self._movers: list[tuple[Mover, _Mesh, np.ndarray, float]] = []
        for m, ids in zip(movers, mover_sets, strict=True):
            T_body_world = np.linalg.inv(body_pose(data, int(m.body_id)))
            mv, mf, mg = mirror_geoms(model, data, ids, T_body_world, sagitta_m=sagitta_m)
            mesh = _Mesh.build(mv, mf, mg, make_scene=self._make_mover_scene) if len(mf) \
                else None
            if mesh is None:
                continue
            centre = 0.5 * (mv.min(0) + mv.max(0)).astype(np.float64)
            radius = float(np.linalg.norm(mv - centre, axis=1).max())
            self._movers.append((m, mesh, centre, radius))
            self.triangles += mesh.triangles

    @property
    def threads(self) -> int:
        """Threads tracing the static scene."""
        return self.runner.threads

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
        o, d = check_rays(origins, dirs, unit_dirs, np.float32)
        if groups is None:
            groups = TimeGroups.from_times(self.data.time if times is None else times, len(o))
        hits = self._trace(o, d, None, max_range, groups)
        hits.distance = hits.distance.astype(np.float64)
        return hits

    def cast_generated(self, n: int, make_rays: RayMaker, max_range: float,
                       groups: TimeGroups) -> tuple[RayHits, np.ndarray, np.ndarray]:
        """Cast ``n`` rays that ``make_rays`` writes chunk by chunk (in the worker threads).

        Returns (hits with float32 ``distance``, origins (n,3) float32, dirs (n,3) float32).
        """
        o = np.empty((n, 3), np.float32)
        d = np.empty((n, 3), np.float32)
        return self._trace(o, d, make_rays, max_range, groups), o, d

    def _trace(self, o: np.ndarray, d: np.ndarray, make_rays: RayMaker | None, max_range: float,
               groups: TimeGroups) -> RayHits:
        n = len(o)
        dist = np.full(n, np.inf, np.float32)
        geom = np.full(n, -1, np.int32)
        normal = np.zeros((n, 3), np.float32)
        poses = [mover.pose_at(groups.times) for mover, *_ in self._movers]  # (K,4,4) each
        tests = [self._candidate_test(o, d, dist, groups, max_range, centre, radius, T)
                 for (_, _, centre, radius), T in zip(self._movers, poses, strict=True)]
        cand: list[dict[int, np.ndarray]] = [{} for _ in tests]  # chunk start -> ray ids

        static = self._static
        prim = None
        if self.batch_static and static is not None:
            if make_rays is not None:
                self.runner.run(lambda c: make_rays(c, o[c], d[c]), n)
            prim = static.scene.run(o, d, dists=np.full(n, max_range, np.float32))

        def work(c: slice) -> None:
            if make_rays is not None and prim is None:
                make_rays(c, o[c], d[c])
            if prim is not None:
                static.finish_into(prim[c], o[c], d[c], dist[c], geom[c], normal[c])
            elif static is not None:
                static.intersect_into(o[c], d[c], max_range, dist[c], geom[c], normal[c])
            for found, test in zip(cand, tests, strict=True):
                found[c.start] = np.flatnonzero(test(c)) + c.start

        self.runner.run(work, n)
        for found, (_, mesh, _, _), T in zip(cand, self._movers, poses, strict=True):
            rays = np.concatenate([found[k] for k in sorted(found)] or [np.zeros(0, np.intp)])
            _cast_mover(o, d, dist, geom, normal, groups, max_range, T, mesh, rays)
        return RayHits(dist, geom, normal)

    @staticmethod
    def _candidate_test(o: np.ndarray, d: np.ndarray, dist: np.ndarray, groups: TimeGroups,
                        max_range: float, centre: np.ndarray, radius: float,
                        T: np.ndarray) -> Callable[[slice], np.ndarray]:
        """Per chunk: which rays may hit a mover (bounding sphere at poses T (K,4,4)).

        With per-group origins, a cone test (angle to the centre vs angular radius). Else the
        ray must pass within the radius before its static hit (:func:`_sphere_hit`), tested
        only on rays that a cone from ``groups.near_origins`` widened by ``CONE_MARGIN_M``
        lets through when those are given (a cheap superset: same candidates, less work).
        """
        c_world = T[:, :3, :3] @ centre + T[:, :3, 3]  # (K,3)
        if groups.origins is not None:
            u, cos_a = _view_cone(c_world, groups.origins, radius)

            def cone(c: slice) -> np.ndarray:
                idx = groups.index[c]
                return _dot3(d[c], np.take(u, idx, axis=0)) >= np.take(cos_a, idx)
            return cone
        c32 = c_world.astype(np.float32)
        near = groups.near_origins
        if near is not None:
            u, cos_a = _view_cone(c_world, np.asarray(near, np.float64), radius + CONE_MARGIN_M)

        def sphere(c: slice) -> np.ndarray:
            idx = groups.index[c]
            if near is None:
                limit = np.minimum(dist[c], np.float32(max_range))
                return _sphere_hit(o[c], d[c], np.take(c32, idx, axis=0), radius, limit)
            pre = np.flatnonzero(_dot3(d[c], np.take(u, idx, axis=0)) >= np.take(cos_a, idx))
            oc, dc = np.take(o[c], pre, axis=0), np.take(d[c], pre, axis=0)
            limit = np.minimum(np.take(dist[c], pre), np.float32(max_range))
            hit = _sphere_hit(oc, dc, np.take(c32, np.take(idx, pre), axis=0), radius, limit)
            mask = np.zeros(len(idx), bool)
            mask[pre[hit]] = True
            return mask
        return sphere

    def trace_static(self, origins: np.ndarray, dirs: np.ndarray, max_range: float) -> np.ndarray:
        """Embree traversal of the static scene only: triangle id per ray (N,) int32, -1 miss.

        For benchmarks: the floor under :meth:`cast` (no distances, normals or movers; one
        thread). ``origins``/``dirs`` (N,3) float32 C-contiguous, world frame, unit dirs.
        """
        if self._static is None:
            return np.full(len(origins), -1, np.int32)
        return self._static.scene.run(origins, dirs,
                                      dists=np.full(len(origins), max_range, np.float32))


def _view_cone(c_world: np.ndarray, origins: np.ndarray,
               radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A sphere's view cone per time group: direction (K,3) and cosine of its half angle (K,).

    Unit direction float32 from the group's origin (K,3) to the sphere's centre ``c_world``
    (K,3), and the cosine float32 of its angular ``radius`` (-2 when the origin is inside).
    """
    u = c_world - origins
    dist_c = np.linalg.norm(u, axis=1)
    inside = dist_c <= radius
    u = (u / np.maximum(dist_c, 1e-9)[:, None]).astype(np.float32)
    cos_a = np.where(inside, -2.0, np.sqrt(np.clip(1 - (radius / np.maximum(
        dist_c, 1e-9)) ** 2, 0, 1))).astype(np.float32)
    return u, cos_a


def _cast_mover(o: np.ndarray, d: np.ndarray, dist: np.ndarray, geom: np.ndarray,
                normal: np.ndarray, groups: TimeGroups, max_range: float, T: np.ndarray,
                mesh: _Mesh, cand: np.ndarray) -> None:
    """Intersect candidate rays with a mover at poses T (K,4,4) (in place: nearer hit wins)."""
    if not len(cand):
        return
    limit = np.minimum(dist[cand], np.float32(max_range))
    k = groups.index[cand]
    R, p = T[k, :3, :3], T[k, :3, 3]
    lo = np.einsum("nji,nj->ni", R, o[cand] - p).astype(np.float32)  # R^T (o - p)
    ld = np.einsum("nji,nj->ni", R, d[cand]).astype(np.float32)
    hit, t, prim = mesh.intersect(lo, ld, limit)
    closer = t < limit[hit]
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
