"""The ``geometric`` segmenter: promptable range-image segmentation, no weights.

In the style of Bogoslavskyi & Stachniss (2016), on the rendered virtual view:

1. Normals from the camera-frame xyz image (per axis, the one-sided difference with the smaller
   3D step, so depth edges do not bend them). A pixel is a ground candidate when its normal is
   within ``ground_max_slope_deg`` of "up" (camera frame, default -y).
2. Ground: candidates linked to 4-neighbour candidates whose height differs by less than
   ``ground_step_m`` and less than the slope allows; linked groups of at least
   ``ground_min_fraction`` of the filled pixels, or touching the bottom image row, are ground.
3. Objects: non-ground 4-neighbours are linked when the Bogoslavskyi angle
   beta = atan2(d2 sin a, d1 - d2 cos a) (d1 >= d2 the two ranges, a the angle between the
   pixel rays) exceeds ``beta_deg`` (no depth discontinuity) and their intensity (HSV value)
   differs by at most ``intensity_edge`` (no intensity edge).
4. Labels are the connected components of these links, computed once per image (union-find
   over the pixels, compiled); a prompt's mask is the component holding the prompt pixel
   (empty if that pixel is empty). A prompt on the ground returns the ground region, and an
   object standing on the ground is cut from it: ground and non-ground pixels never link.
"""

from __future__ import annotations

import math
from collections.abc import Hashable

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from lasersam.parallel import beside
from lasersam.segmenters.base import Segmenter, register_segmenter
from lasersam.types import LaserSAMError, PinholeCamera
from lasersam.union_find import find, union
from lasersam.views import HUE_RANGE_M, VirtualView


@numba.njit(cache=True, nogil=True)
def _steps(xyz, filled, dr, dc):  # pragma: no cover (compiled)
    """3D steps from each pixel to its neighbour at (+dr, +dc).

    Returns the (h, w, 3) difference, (h, w) length and (h, w) both-valid, with
    (h, w) = (H - dr, W - dc).
    """
    H, W = filled.shape
    h, w = H - dr, W - dc
    d = np.empty((h, w, 3), np.float32)
    n = np.empty((h, w), np.float32)
    ok = np.empty((h, w), np.bool_)
    for r in range(h):
        for c in range(w):
            d0 = xyz[r + dr, c + dc, 0] - xyz[r, c, 0]
            d1 = xyz[r + dr, c + dc, 1] - xyz[r, c, 1]
            d2 = xyz[r + dr, c + dc, 2] - xyz[r, c, 2]
            d[r, c, 0], d[r, c, 1], d[r, c, 2] = d0, d1, d2
            n[r, c] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            ok[r, c] = filled[r, c] & filled[r + dr, c + dc]
    return d, n, ok


@numba.njit(cache=True, nogil=True, inline="always")
def _tangent(d, n, ok, r, c, dr, dc, H, W):  # pragma: no cover (compiled)
    """Tangent at pixel (r, c) along (dr, dc) from that direction's :func:`_steps`.

    The one-sided difference with the smaller 3D step among valid neighbours (forward on
    ties; zero where neither neighbour is valid), so depth edges do not bend the normal.
    """
    inf = np.float32(np.inf)
    zero = np.float32(0.0)
    n_fwd = n_bwd = inf
    f0 = f1 = f2 = b0 = b1 = b2 = zero
    if r + dr < H and c + dc < W:
        f0, f1, f2 = d[r, c, 0], d[r, c, 1], d[r, c, 2]
        if ok[r, c]:
            n_fwd = n[r, c]
    if r - dr >= 0 and c - dc >= 0:
        rb, cb = r - dr, c - dc
        b0, b1, b2 = d[rb, cb, 0], d[rb, cb, 1], d[rb, cb, 2]
        if ok[rb, cb]:
            n_bwd = n[rb, cb]
    if n_fwd <= n_bwd:
        t0, t1, t2, m = f0, f1, f2, n_fwd
    else:
        t0, t1, t2, m = b0, b1, b2, n_bwd
    if not np.isfinite(m):  # zeroed as a product with 0 (keeps the sign of zero)
        t0, t1, t2 = t0 * zero, t1 * zero, t2 * zero
    return t0, t1, t2


@numba.njit(cache=True, nogil=True, inline="always")
def _tangent_inner(d, n, ok, r, c, dr, dc):  # pragma: no cover (compiled)
    """:func:`_tangent` at a pixel with both neighbours inside the image, branch-free.

    The same choice and the same bits (a product with 1 or 0 keeps the chosen step, or zeroes
    it keeping its sign), written as selects so that the loop over pixels has no
    data-dependent branches (``_tangent``'s cost ~4x).
    """
    inf = np.float32(np.inf)
    rb, cb = r - dr, c - dc
    n_fwd = n[r, c] if ok[r, c] else inf
    n_bwd = n[rb, cb] if ok[rb, cb] else inf
    fwd = n_fwd <= n_bwd
    k = np.float32(1.0) if min(n_fwd, n_bwd) < inf else np.float32(0.0)
    t0 = d[r, c, 0] if fwd else d[rb, cb, 0]
    t1 = d[r, c, 1] if fwd else d[rb, cb, 1]
    t2 = d[r, c, 2] if fwd else d[rb, cb, 2]
    return t0 * k, t1 * k, t2 * k


@numba.njit(cache=True, nogil=True, inline="always")
def _pair_links(filled, cand, height, value, rng, step, ra, ca, rb, cb, sin_a, cos_a,
                tan_slope, step_m, beta_min, tan_beta, edge):  # pragma: no cover (compiled)
    """(ground link, object link) of neighbouring pixels a = (ra, ca), b = (rb, cb).

    ``step`` is their 3D distance. Branch-free, so that the loops over pixels vectorise.
    """
    both = filled[ra, ca] & filled[rb, cb]
    dh = abs(height[ra, ca] - height[rb, cb])
    horiz = np.sqrt(max(step * step - dh * dh, np.float32(0.0)))
    g = (both & cand[ra, ca] & cand[rb, cb] & (dh <= step_m)
         & (dh <= tan_slope * horiz + np.float32(0.05)))
    far = max(rng[ra, ca], rng[rb, cb])
    near = min(rng[ra, ca], rng[rb, cb])
    o = both & (abs(value[ra, ca] - value[rb, cb]) <= edge)
    if o:
        o = _beta_above(near * sin_a, far - near * cos_a, beta_min, tan_beta)
    return g, o


@numba.njit(cache=True, nogil=True, inline="always")
def _beta_above(y, x, beta_min, tan_beta):  # pragma: no cover (compiled)
    """``arctan2(y, x) > beta_min`` for ``y >= 0`` and ``beta_min`` in (0, pi/2), decided exactly.

    The boundary is the ray ``y = x * tan_beta`` with ``tan_beta`` the float32 tangent of
    ``beta_min``. For ``x > 0`` the pair is above it when ``y > x * tan_beta``, compared in
    float64, where the product of two float32 numbers is exact: no rounding anywhere, so the
    answer is the same on every CPU and in every build (no libm ``atan2``, whose last bit
    differs between numpy's and numba's and between SIMD paths). It equals float32 ``arctan2``'s
    answer except within a few float32 ULP of the boundary (the rounding of ``tan_beta`` and of
    ``arctan2`` itself), where this rule is the definition. A pair exactly on the boundary is
    not above it. ``x <= 0`` is 90 deg or more: above when ``y > 0`` or ``x < 0``
    (``arctan2(0, 0) = 0``: a degenerate pair is not above).
    """
    if x <= 0:
        return y > 0 or x < 0
    return np.float64(y) > np.float64(x) * np.float64(tan_beta)


@numba.njit(cache=True, nogil=True)
def _links(xyz, filled, value, rng, sin_h, cos_h, sin_v, cos_v, up, cos_slope, tan_slope,
           step_m, beta_min, tan_beta, edge, cand, hg, ho, vg, vo):  # pragma: no cover (compiled)
    """Steps 1-3 of the module docstring over the (H, W, 3) float32 camera-frame xyz image.

    Writes ``cand`` (H, W) ground candidates and the ground/object links ``hg``/``ho``
    (H, W-1: pixel and its right neighbour) and ``vg``/``vo`` (H-1, W: pixel and the one
    below). All arithmetic is float32 (thresholds as float32), in the order of the numpy
    expressions this replaced, so the links are bit-for-bit the same.
    """
    H, W = filled.shape
    d_h, n_h, ok_h = _steps(xyz, filled, 0, 1)
    d_v, n_v, ok_v = _steps(xyz, filled, 1, 0)
    height = np.empty((H, W), np.float32)
    eps = np.float32(1e-9)
    for r in range(H):
        inner_row = 0 < r < H - 1
        for c in range(W):
            height[r, c] = xyz[r, c, 0] * up[0] + xyz[r, c, 1] * up[1] + xyz[r, c, 2] * up[2]
            if inner_row and 0 < c < W - 1:  # the border's pixels take the general path
                a0, a1, a2 = _tangent_inner(d_h, n_h, ok_h, r, c, 0, 1)  # along columns
                b0, b1, b2 = _tangent_inner(d_v, n_v, ok_v, r, c, 1, 0)  # along rows
            else:
                a0, a1, a2 = _tangent(d_h, n_h, ok_h, r, c, 0, 1, H, W)
                b0, b1, b2 = _tangent(d_v, n_v, ok_v, r, c, 1, 0, H, W)
            n0 = a1 * b2 - a2 * b1  # normal = column tangent x row tangent
            n1 = a2 * b0 - a0 * b2
            n2 = a0 * b1 - a1 * b0
            nlen = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            n_up = abs(n0 * up[0] + n1 * up[1] + n2 * up[2])
            cand[r, c] = filled[r, c] & (nlen > eps) & (n_up > cos_slope * nlen)
    for r in range(H):
        for c in range(W - 1):
            hg[r, c], ho[r, c] = _pair_links(
                filled, cand, height, value, rng, n_h[r, c], r, c, r, c + 1,
                sin_h[r, c], cos_h[r, c], tan_slope, step_m, beta_min, tan_beta, edge)
    for r in range(H - 1):
        for c in range(W):
            vg[r, c], vo[r, c] = _pair_links(
                filled, cand, height, value, rng, n_v[r, c], r, c, r + 1, c,
                sin_v[r, c], cos_v[r, c], tan_slope, step_m, beta_min, tan_beta, edge)


@numba.njit(cache=True, nogil=True)
def _pixel_components(nodes, h_link, v_link, out):  # pragma: no cover (compiled)
    """:meth:`GeometricSegmenter._components` into ``out`` (H, W) int64."""
    H, W = nodes.shape
    parent = np.arange(H * W)
    for r in range(H):
        for c in range(W):
            if not nodes[r, c]:
                continue
            i = r * W + c
            if c + 1 < W and h_link[r, c] and nodes[r, c + 1]:
                union(parent, i, i + 1)
            if r + 1 < H and v_link[r, c] and nodes[r + 1, c]:
                union(parent, i, i + W)
    label = np.zeros(H * W, np.int64)
    n_lab = 0
    for r in range(H):
        for c in range(W):
            if not nodes[r, c]:
                out[r, c] = 0
                continue
            root = find(parent, r * W + c)
            if label[root] == 0:
                n_lab += 1
                label[root] = n_lab
            out[r, c] = label[root]


class GeometricSegmenter(Segmenter):
    """Range/normal/intensity region segmentation of a virtual view (see module docstring)."""

    name = "geometric"

    def __init__(
        self,
        camera: PinholeCamera | None = None,
        beta_deg: float = 10.0,
        ground_max_slope_deg: float = 20.0,
        ground_step_m: float = 0.3,
        ground_min_fraction: float = 0.02,
        intensity_edge: float = 50.0,
        up_cam: tuple[float, float, float] = (0.0, -1.0, 0.0),
    ) -> None:
        """Configure the thresholds.

        Args:
            camera: camera for :meth:`set_image` (xyz recovered from hue); ``set_view`` uses
                the view's own camera.
            beta_deg: minimum Bogoslavskyi angle [deg] for two pixels to be one object.
            ground_max_slope_deg: maximum normal tilt from "up" [deg] for ground.
            ground_step_m: maximum height step [m] between linked ground pixels.
            ground_min_fraction: smallest ground region, as a fraction of filled pixels.
            intensity_edge: largest HSV-value difference (0-255) inside one object.
            up_cam: (3,) "up" direction in the camera frame.
        """
        if not 0.0 < beta_deg < 90.0:
            raise LaserSAMError(f"beta_deg must be in (0, 90), got {beta_deg}")
        self.camera = camera or PinholeCamera()
        self.beta = math.radians(beta_deg)
        self.cos_slope = math.cos(math.radians(ground_max_slope_deg))
        self.tan_slope = math.tan(math.radians(ground_max_slope_deg))
        self.ground_step_m = float(ground_step_m)
        self.ground_min_fraction = float(ground_min_fraction)
        self.intensity_edge = float(intensity_edge)
        up = np.asarray(up_cam, np.float32)
        self.up = up / np.linalg.norm(up)
        self._alpha_cache: dict[PinholeCamera, tuple[NDArray, ...]] = {}
        self.labels: NDArray[np.int64] | None = None
        self.ground: NDArray[np.bool_] | None = None
        self._filled: NDArray[np.bool_] | None = None

    # ---- image input -------------------------------------------------------------------
    def set_image(self, image: NDArray[np.uint8]) -> None:
        """Segment from RGB alone: camera z from hue (30 m scale), intensity from value."""
        img = self.check_image(image)
        H, W = img.shape[:2]
        cam = self.camera
        if cam.shape != (H, W):
            cam = PinholeCamera(W, H, cam.fov_u_deg, cam.fov_v_deg)
        hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2HSV_FULL)
        filled = img.any(axis=2)
        z = hsv[..., 0].astype(np.float32) * (HUE_RANGE_M / 255.0)
        u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
        xyz = np.stack([(u - cam.c_u) / cam.f_u * z, (v - cam.c_v) / cam.f_v * z, z], -1)
        xyz = (xyz * filled[..., None]).astype(np.float32)
        self._set(self._regions(cam, xyz, filled, hsv[..., 2].astype(np.float32)))

    def set_view(self, view: VirtualView) -> None:
        """Segment a rendered view using its exact (filled) camera-frame xyz image."""
        self._set(self._view_regions(view))

    def segment_pair(
        self,
        live: VirtualView,
        map_view: VirtualView,
        points: NDArray[np.int64],
        map_key: Hashable | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Masks at the same prompts in both views, the two views segmented in parallel.

        The map view is segmented on the worker thread (:func:`lasersam.parallel.beside`)
        while this one segments the live view (the kernels release the GIL). Same masks as
        ``set_view`` + ``predict`` on each view.
        """
        pending = beside(self._view_regions, map_view)
        self._set(self._view_regions(live))
        live_masks = self.predict(points)
        self._set(pending.result())
        return live_masks, self.predict(points)

    # ---- segmentation --------------------------------------------------------------------
    def _set(self, regions: tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]
             ) -> None:
        self.labels, self.ground, self._filled = regions

    def _view_regions(self, view: VirtualView) -> tuple[NDArray, NDArray, NDArray]:
        return self._regions(view.camera, view.xyz_cam, view.filled,
                             view.hsv[..., 2].astype(np.float32), view.range_m)

    def _alphas(self, cam: PinholeCamera) -> tuple[NDArray, ...]:
        """(sin_h, cos_h, sin_v, cos_v) of the angles between adjacent pixel rays.

        Horizontal neighbours (H, W-1), vertical ones (H-1, W); float32, cached per camera.
        """
        if cam not in self._alpha_cache:
            r = cam.pixel_rays()
            ah = np.arccos(np.clip((r[:, 1:] * r[:, :-1]).sum(-1), -1.0, 1.0)).astype(np.float32)
            av = np.arccos(np.clip((r[1:] * r[:-1]).sum(-1), -1.0, 1.0)).astype(np.float32)
            self._alpha_cache[cam] = (np.sin(ah), np.cos(ah), np.sin(av), np.cos(av))
        return self._alpha_cache[cam]

    def _regions(
        self,
        cam: PinholeCamera,
        xyz: NDArray,
        filled: NDArray[np.bool_],
        value: NDArray,
        rng: NDArray | None = None,
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]:
        """(labels (H, W) int64, ground (H, W) bool, filled) of one image; no state changed."""
        H, W = filled.shape
        # a view's xyz and range are strided channels of one image: read in place, not copied
        xyz = np.asarray(xyz, np.float32)
        filled = np.ascontiguousarray(filled, bool)
        if rng is None:
            x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
            rng = np.sqrt(x * x + y * y + z * z)
        sin_h, cos_h, sin_v, cos_v = self._alphas(cam)
        f32 = np.float32
        cand = np.empty((H, W), bool)
        hg, ho = np.empty((H, W - 1), bool), np.empty((H, W - 1), bool)
        vg, vo = np.empty((H - 1, W), bool), np.empty((H - 1, W), bool)
        _links(xyz, filled, np.ascontiguousarray(value, np.float32),
               np.asarray(rng, np.float32), sin_h, cos_h, sin_v, cos_v, self.up,
               f32(self.cos_slope), f32(self.tan_slope), f32(self.ground_step_m),
               f32(self.beta), f32(math.tan(self.beta)), f32(self.intensity_edge), cand, hg, ho,
               vg, vo)

        # Pass 1: ground regions.
        glab = self._components(filled, hg, vg)
        sizes = np.bincount(glab.reshape(-1))
        n_filled = max(int(filled.sum()), 1)
        big = sizes >= self.ground_min_fraction * n_filled
        big[0] = False  # label 0 = empty pixels
        bottom = np.zeros_like(big)
        bottom[glab[-1][cand[-1]]] = True
        ground = cand & (big | bottom)[glab]
        # Pass 2: objects over non-ground pixels; ground links kept so ground stays one region.
        ng = filled & ~ground
        ho &= ng[:, :-1] & ng[:, 1:]
        vo &= ng[:-1] & ng[1:]
        hg &= ground[:, :-1] & ground[:, 1:]
        vg &= ground[:-1] & ground[1:]
        return self._components(filled, ho | hg, vo | vg), ground, filled

    @staticmethod
    def _components(
        nodes: NDArray[np.bool_], h_link: NDArray[np.bool_], v_link: NDArray[np.bool_]
    ) -> NDArray[np.int64]:
        """Connected components of a pixel graph -> (H, W) labels (0 for non-node pixels).

        ``h_link`` (H, W-1) joins (r, c)-(r, c+1), ``v_link`` (H-1, W) joins (r, c)-(r+1, c),
        where both pixels are nodes. Labels are 1, 2, ... in raster order of each component's
        first pixel (union-find, one compiled pass).
        """
        out = np.empty(nodes.shape, np.int64)
        _pixel_components(np.ascontiguousarray(nodes), np.ascontiguousarray(h_link),
                          np.ascontiguousarray(v_link), out)
        return out

    def predict(self, points: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Masks (k, H, W) bool: the labelled region holding each (x, y) prompt pixel."""
        if self.labels is None or self._filled is None:
            raise LaserSAMError("predict() called before set_image()/set_view()")
        H, W = self._filled.shape
        p = self.check_points(points, (H, W))
        lab = self.labels
        out = np.zeros((len(p), H, W), bool)
        for i, (x, y) in enumerate(p):  # loop over the k prompts only
            if self._filled[y, x]:
                out[i] = (lab == lab[y, x]) & self._filled
        return out


@register_segmenter("geometric")
def _build_geometric(**options: object) -> Segmenter:
    """Registry builder; options are :class:`GeometricSegmenter` keyword arguments."""
    options.pop("checkpoint", None)
    options.pop("device", None)
    return GeometricSegmenter(**options)  # type: ignore[arg-type]
