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
4. Labels are the connected components of these links, computed once per image (OpenCV
   labelling on a doubled grid); a prompt's mask is the component holding the prompt pixel
   (empty if that pixel is empty). A prompt on the ground returns the ground region, and an
   object standing on the ground is cut from it: ground and non-ground pixels never link.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from lasersam.segmenters.base import Segmenter, register_segmenter
from lasersam.types import LaserSAMError, PinholeCamera
from lasersam.views import HUE_RANGE_M, VirtualView


def _one_sided_tangent(
    P: NDArray, ok: NDArray, axis: int
) -> tuple[NDArray, NDArray]:
    """Tangent along image ``axis`` (0 rows, 1 cols) of the planar xyz image P (3, H, W).

    Per pixel, the one-sided difference with the smaller 3D step among valid neighbours
    (zero where neither neighbour is valid). Returns (tangent (3, H, W), step length between
    pixel i and i+1 along ``axis``, shape (H-1, W) or (H, W-1); inf where a pixel is invalid).
    """
    d = np.diff(P, axis=axis + 1)
    if axis == 0:
        pair_ok = ok[:-1] & ok[1:]
    else:
        pair_ok = ok[:, :-1] & ok[:, 1:]
    n = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    n[~pair_ok] = np.inf
    # pad so that index i holds the step i -> i+1 (forward) or i-1 -> i (backward)
    if axis == 0:
        pad_n = np.full((1, n.shape[1]), np.inf, np.float32)
        pad_d = np.zeros((3, 1, n.shape[1]), np.float32)
        n_fwd, n_bwd = np.vstack([n, pad_n]), np.vstack([pad_n, n])
        d_fwd, d_bwd = np.concatenate([d, pad_d], 1), np.concatenate([pad_d, d], 1)
    else:
        pad_n = np.full((n.shape[0], 1), np.inf, np.float32)
        pad_d = np.zeros((3, n.shape[0], 1), np.float32)
        n_fwd, n_bwd = np.hstack([n, pad_n]), np.hstack([pad_n, n])
        d_fwd, d_bwd = np.concatenate([d, pad_d], 2), np.concatenate([pad_d, d], 2)
    # where both are inf, d_bwd is taken; its entries there are zeros or an invalid pair's
    # difference, so zero them via the finiteness of the chosen length
    use_fwd = n_fwd <= n_bwd
    t = np.where(use_fwd, d_fwd, d_bwd)
    t *= np.isfinite(np.where(use_fwd, n_fwd, n_bwd))
    return t, n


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
        self._segment(cam, xyz, filled, hsv[..., 2].astype(np.float32))

    def set_view(self, view: VirtualView) -> None:
        """Segment a rendered view using its exact (filled) camera-frame xyz image."""
        self._segment(view.camera, view.xyz_cam, view.filled,
                      view.hsv[..., 2].astype(np.float32), view.range_m)

    # ---- segmentation --------------------------------------------------------------------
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

    def _segment(
        self,
        cam: PinholeCamera,
        xyz: NDArray,
        filled: NDArray[np.bool_],
        value: NDArray,
        rng: NDArray | None = None,
    ) -> None:
        H, W = filled.shape
        P = np.ascontiguousarray(np.moveaxis(xyz.astype(np.float32, copy=False), -1, 0))
        t_col, step_col = _one_sided_tangent(P, filled, axis=1)
        t_row, step_row = _one_sided_tangent(P, filled, axis=0)
        # normal = t_col x t_row, planar
        n0 = t_col[1] * t_row[2] - t_col[2] * t_row[1]
        n1 = t_col[2] * t_row[0] - t_col[0] * t_row[2]
        n2 = t_col[0] * t_row[1] - t_col[1] * t_row[0]
        nlen = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        up = self.up
        n_up = np.abs(n0 * up[0] + n1 * up[1] + n2 * up[2])
        cand = filled & (nlen > 1e-9) & (n_up > self.cos_slope * nlen)
        height = P[0] * up[0] + P[1] * up[1] + P[2] * up[2]
        if rng is None:
            rng = np.sqrt(P[0] * P[0] + P[1] * P[1] + P[2] * P[2])
        sin_h, cos_h, sin_v, cos_v = self._alphas(cam)

        def pairs(sl_a: tuple, sl_b: tuple, sin_a: NDArray, cos_a: NDArray, step: NDArray
                  ) -> tuple:
            both = filled[sl_a] & filled[sl_b]
            dh = np.abs(height[sl_a] - height[sl_b])
            g = both & cand[sl_a] & cand[sl_b] & (dh <= self.ground_step_m)
            horiz = np.sqrt(np.maximum(np.where(np.isfinite(step), step, 0.0) ** 2 - dh**2, 0.0))
            g &= dh <= self.tan_slope * horiz + 0.05
            d1 = np.maximum(rng[sl_a], rng[sl_b])
            d2 = np.minimum(rng[sl_a], rng[sl_b])
            beta = np.arctan2(d2 * sin_a, d1 - d2 * cos_a)
            o = both & (beta > self.beta)
            o &= np.abs(value[sl_a] - value[sl_b]) <= self.intensity_edge
            return g, o

        cols = ((slice(None), slice(0, -1)), (slice(None), slice(1, None)))
        rows = ((slice(0, -1), slice(None)), (slice(1, None), slice(None)))
        hg, ho = pairs(*cols, sin_h, cos_h, step_col)
        vg, vo = pairs(*rows, sin_v, cos_v, step_row)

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
        self.labels = self._components(filled, ho | hg, vo | vg)
        self.ground = ground
        self._filled = filled

    @staticmethod
    def _components(
        nodes: NDArray[np.bool_], h_link: NDArray[np.bool_], v_link: NDArray[np.bool_]
    ) -> NDArray[np.int64]:
        """Connected components of a pixel graph -> (H, W) labels (0 for non-node pixels).

        ``h_link`` (H, W-1) joins (r, c)-(r, c+1), ``v_link`` (H-1, W) joins (r, c)-(r+1, c).
        The graph is drawn on a doubled grid (nodes at even, links at odd coordinates) and
        labelled by OpenCV's 4-connected component labelling.
        """
        H, W = nodes.shape
        grid = np.zeros((2 * H - 1, 2 * W - 1), np.uint8)
        grid[::2, ::2] = nodes
        grid[::2, 1::2] = h_link
        grid[1::2, ::2] = v_link
        _, lab = cv2.connectedComponents(grid, connectivity=4, ltype=cv2.CV_32S)
        return lab[::2, ::2].astype(np.int64)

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
