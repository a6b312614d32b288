"""The reference caster: MuJoCo's own ``mj_multiRay`` on the geoms the Embree mirror holds."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from sim.sensors.raycast.parallel import ChunkRunner
from sim.sensors.raycast.rays import RayHits, TimeGroups, body_pose, check_rays, split_geoms
from sim.world.types import GeomLabels, Mover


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
        self.runner = ChunkRunner(1)  # mj_multiRay runs on the calling thread
        static_ids, mover_sets = split_geoms(model, labels, movers, geom_ids)
        self._ids = np.concatenate([static_ids, *mover_sets]).astype(np.int64)
        self._movers = []
        for m, ids in zip(movers, mover_sets, strict=True):
            T_bw = np.linalg.inv(body_pose(data, int(m.body_id)))
            R_local = np.einsum("ij,gjk->gik", T_bw[:3, :3], data.geom_xmat[ids].reshape(-1, 3, 3))
            p_local = data.geom_xpos[ids] @ T_bw[:3, :3].T + T_bw[:3, 3]
            self._movers.append((m, ids, R_local, p_local))

    def cast(
        self, origins: np.ndarray, dirs: np.ndarray, max_range: float,
        times: np.ndarray | float | None = None, groups: TimeGroups | None = None,
        unit_dirs: bool = False,
    ) -> RayHits:
        """Same contract as :meth:`EmbreeCaster.cast`."""
        o, d = check_rays(origins, dirs, unit_dirs)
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

    def cast_generated(self, n: int, make_rays: Callable[[slice, np.ndarray, np.ndarray], None],
                       max_range: float, groups: TimeGroups
                       ) -> tuple[RayHits, np.ndarray, np.ndarray]:
        """Same contract as :meth:`EmbreeCaster.cast_generated` (all rays in one chunk)."""
        o = np.empty((n, 3), np.float32)
        d = np.empty((n, 3), np.float32)
        make_rays(slice(0, n), o, d)
        return self.cast(o, d, max_range, groups=groups, unit_dirs=True), o, d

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
