"""Virtual camera views: project a cloud into the pinhole camera, colour it, fill the gaps.

Colour model (paper, DESIGN.md "colour"): HSV with H = z_cam * 255 / 30 m clipped to 255,
S = 255, V = min(sqrt(intensity) * 15.5, 255). Hue is stored on the full 0-255 byte scale
(not OpenCV's 0-179 half scale), so RGB conversion uses ``cv2.COLOR_HSV2RGB_FULL``, which
reads hue as 0-255 for 0-360 deg.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from lasersam.types import PinholeCamera, PointCloud

HUE_RANGE_M = 30.0  # camera z mapped over the full hue range
VALUE_GAIN = 15.5  # V = sqrt(intensity) * gain
SATURATION = 255
_KEY_BITS = 26  # low bits of the z-buffer key hold the point index (up to 67M points)
CULL_CELL_M = 4.0  # cell size of the frustum-culling grid of large (map) clouds
# the cull's spheres are padded by this [m]: the z-buffer tests each point in float32 (and the
# cell test's products are BLAS's, rounded per CPU), so a point exactly on its cell's sphere and
# on a frustum plane must not be culled by a last-bit difference; 1 cm >> float32 rounding of
# coordinates below 10 km, and adds almost no candidates to 4 m cells
CULL_PAD_M = 0.01


class _CellGrid:
    """Points of a cloud bucketed into cubic cells (built once per cloud, for culling)."""

    def __init__(self, xyz: NDArray, cell_m: float) -> None:
        key = np.floor(xyz / cell_m).astype(np.int64)
        key -= key.min(axis=0)
        dims = key.max(axis=0) + 1
        flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
        self.order = np.argsort(flat, kind="stable")
        cells, self.starts, counts = np.unique(flat[self.order], return_index=True,
                                               return_counts=True)
        self.ends = self.starts + counts
        # the (3, N) float32 points in cell order: a frustum's cells are runs of this array,
        # so gathering them reads memory in order
        self.xyz32_t = np.ascontiguousarray(xyz[self.order].T, dtype=np.float32)
        # cell centre = mean of its points; radius = farthest point from it
        sums = np.add.reduceat(xyz[self.order], self.starts, axis=0)
        self.centres = sums / counts[:, None]
        d = np.linalg.norm(xyz[self.order] - np.repeat(self.centres, counts, axis=0), axis=1)
        self.radius = np.maximum.reduceat(d, self.starts)

    def candidates(self, T: NDArray, cam: PinholeCamera, min_depth_m: float) -> NDArray:
        """Runs of points in cells whose padded bounding sphere meets the view frustum.

        Returns (K, 2) int64 [start, end) ranges of positions in the cell order, ascending;
        ``order[positions]`` are their cloud indices.
        """
        c = self.centres @ T[:3, :3].T + T[:3, 3]
        r = self.radius + CULL_PAD_M
        W, H = cam.width, cam.height
        planes = np.array([
            [cam.f_u, 0.0, cam.c_u], [-cam.f_u, 0.0, W - cam.c_u],
            [0.0, cam.f_v, cam.c_v], [0.0, -cam.f_v, H - cam.c_v],
        ])
        planes /= np.linalg.norm(planes, axis=1, keepdims=True)
        ok = c[:, 2] >= min_depth_m - r
        ok &= ((c @ planes.T) >= -r[:, None]).all(axis=1)
        sel = np.flatnonzero(ok)
        return np.stack([self.starts[sel], self.ends[sel]], axis=1).astype(np.int64)


_GRIDS: weakref.WeakKeyDictionary[PointCloud, _CellGrid] = weakref.WeakKeyDictionary()


def _grid_of(cloud: PointCloud) -> _CellGrid:
    """The culling grid of a cloud, cached per cloud object (weakly; dropped with the cloud)."""
    g = _GRIDS.get(cloud)
    if g is None:
        g = _GRIDS[cloud] = _CellGrid(cloud.xyz, CULL_CELL_M)
    return g


@dataclass(frozen=True, eq=False)
class VirtualView:
    """One rendered virtual camera image and its per-pixel geometry.

    Attributes (H, W from the camera):
        camera: the pinhole camera used.
        index: (H, W) int64 index of the nearest cloud point in each pixel, -1 if empty.
        valid: (H, W) bool, pixel holds a real measurement (``index >= 0``).
        filled: (H, W) bool, pixel is non-empty after the 3x3 fill (``valid`` or interpolated).
        range_m: (H, W) float32 Euclidean range [m] of the pixel's point (filled; 0 where empty).
        xyz_cam: (H, W, 3) float32 camera-frame point [m] (filled; 0 where empty).
        intensity: (H, W) float32 intensity of the pixel's point (real pixels only; 0 elsewhere).
        hsv: (H, W, 3) uint8 HSV image, hue on the 0-255 scale (filled).
        rgb: (H, W, 3) uint8 RGB image for the segmenter (filled; black where empty).
        point_pixel: (N,) int64 flat pixel (row * W + col) of every cloud point, -1 if outside
            the view (behind the camera, nearer than the minimum depth or off the image).
        point_depth: (N,) float32 camera z [m] of every cloud point (0 outside the view).
    """

    camera: PinholeCamera
    index: NDArray[np.int64]
    valid: NDArray[np.bool_]
    filled: NDArray[np.bool_]
    range_m: NDArray[np.float32]
    xyz_cam: NDArray[np.float32]
    intensity: NDArray[np.float32]
    hsv: NDArray[np.uint8]
    rgb: NDArray[np.uint8]
    point_pixel: NDArray[np.int64]
    point_depth: NDArray[np.float32]

    @property
    def in_view(self) -> NDArray[np.bool_]:
        """(N,) bool, the cloud point projects into the image."""
        return self.point_pixel >= 0

    @property
    def is_empty(self) -> bool:
        """True when no point projects into the image."""
        return not bool(self.valid.any())


def hsv_colour(z_cam: NDArray, intensity: NDArray) -> NDArray[np.uint8]:
    """HSV bytes for points: (N,) camera z [m] and intensity -> (N, 3) uint8 (H, S, V).

    H = min(z * 255 / 30, 255) (0-255 hue scale), S = 255, V = min(sqrt(I) * 15.5, 255).
    Values are truncated toward zero to bytes.
    """
    z = np.asarray(z_cam, dtype=np.float32)
    i = np.asarray(intensity, dtype=np.float32)
    out = np.empty((len(z), 3), np.uint8)
    out[:, 0] = np.clip(z * (255.0 / HUE_RANGE_M), 0.0, 255.0).astype(np.uint8)
    out[:, 1] = SATURATION
    out[:, 2] = np.minimum(np.sqrt(np.maximum(i, 0.0)) * VALUE_GAIN, 255.0).astype(np.uint8)
    return out


def fill_empty(image: NDArray, occupied: NDArray[np.bool_]) -> tuple[NDArray, NDArray[np.bool_]]:
    """3x3 normalised fill of empty pixels from their non-empty neighbours only.

    Args:
        image: (H, W) or (H, W, C) array (any numeric dtype).
        occupied: (H, W) bool, pixels holding a value.

    Returns:
        (filled image of the input dtype, (H, W) bool non-empty after filling). Occupied pixels
        are returned unchanged; an empty pixel with k >= 1 occupied 8-neighbours gets their mean
        (rounded for integer dtypes); an empty pixel with no occupied neighbour stays 0.
    """
    occ = occupied.astype(np.float32)
    img = image.astype(np.float32)
    occ_b = occ[..., None] if img.ndim == 3 else occ
    sums = cv2.boxFilter(img * occ_b, -1, (3, 3), normalize=False,
                         borderType=cv2.BORDER_CONSTANT)
    counts = cv2.boxFilter(occ, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    take = (~occupied) & (counts > 0.5)
    if img.ndim == 3:
        sums = sums.reshape(img.shape)  # OpenCV drops a trailing axis of length 1
    mean = sums / np.maximum(counts, 1.0)[..., None] if img.ndim == 3 else sums / np.maximum(
        counts, 1.0)
    if np.issubdtype(image.dtype, np.integer):
        mean = np.rint(mean)
    take_b = take[..., None] if img.ndim == 3 else take
    out = np.where(take_b, mean, img).astype(image.dtype, copy=False)
    return out, occupied | take


def _fill_zero_empty(image: NDArray[np.float32], occupied: NDArray[np.bool_]
                     ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """:func:`fill_empty` of an (H, W, C) float32 image that is 0 wherever not occupied.

    The same result, without masking the image first; the image is filled in place (OpenCV's
    box filter sums, then one compiled pass for the neighbour counts and the means).
    """
    sums = cv2.boxFilter(image, -1, (3, 3), normalize=False,
                         borderType=cv2.BORDER_CONSTANT).reshape(image.shape)
    filled = occupied.copy()
    _fill_zero_empty_kernel(image, sums, occupied, filled)
    return image, filled


@numba.njit(cache=True, nogil=True)
def _fill_zero_empty_kernel(image, sums, occupied, filled):  # pragma: no cover (compiled)
    H, W, C = image.shape
    for r in range(H):
        for c in range(W):
            if occupied[r, c]:
                continue
            count = 0
            for rr in range(max(r - 1, 0), min(r + 2, H)):
                for cc in range(max(c - 1, 0), min(c + 2, W)):
                    count += occupied[rr, cc]
            if count:
                filled[r, c] = True
                k = np.float32(count)
                for ch in range(C):
                    image[r, c, ch] = sums[r, c, ch] / k


def hsv_to_rgb(hsv: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 HSV (hue 0-255 scale) -> (H, W, 3) uint8 RGB via OpenCV's FULL mode."""
    return cv2.cvtColor(np.ascontiguousarray(hsv), cv2.COLOR_HSV2RGB_FULL)


_NO_INDEX = np.zeros(0, np.int64)  # "candidate i is cloud point i"
_NO_KEY = np.iinfo(np.int64).max


@numba.njit(cache=True, nogil=True)
def _zbuffer(xyz_t, runs, base, R, t, f_u, c_u, f_v, c_v, W, H, min_depth, intensity,
             point_pixel, point_depth, index, stack, inten_img):  # pragma: no cover (compiled)
    """One pass of the z-buffer: project every candidate point, keep the nearest per pixel.

    ``xyz_t`` (3, M) float32 points; the candidates are the columns in the (K, 2) [start, end)
    ``runs``; ``base`` (M,) the columns' cloud indices (empty: column i is cloud point i).
    All arithmetic is float32 in the order of the numpy expressions it replaced (the frustum
    tests, ``col = int(x / z * f_u + c_u)``, the 1 mm range key), so results are bit-identical.
    Writes ``point_pixel``/``point_depth`` per cloud point and, per pixel, ``index``, the 7
    ``stack`` channels (H, S, V, x, y, z, range) and ``inten_img`` of the winning point.
    """
    mask = (np.int64(1) << _KEY_BITS) - 1
    zbuf = np.full(W * H, _NO_KEY, np.int64)
    win_x = np.empty(W * H, np.float32)
    win_y = np.empty(W * H, np.float32)
    win_z = np.empty(W * H, np.float32)
    win_r = np.empty(W * H, np.float32)
    lo_u, hi_u = -c_u, np.float32(W) - c_u
    lo_v, hi_v = -c_v, np.float32(H) - c_v
    identity = len(base) == 0
    one, mm = np.float32(1.0), np.float32(1000.0)
    for run in range(runs.shape[0]):
        for i in range(runs[run, 0], runs[run, 1]):
            p0, p1, p2 = xyz_t[0, i], xyz_t[1, i], xyz_t[2, i]
            z = R[2, 0] * p0 + R[2, 1] * p1 + R[2, 2] * p2
            z += t[2]
            if not z >= min_depth:
                continue
            x = R[0, 0] * p0 + R[0, 1] * p1 + R[0, 2] * p2
            x += t[0]
            fx = x * f_u
            if not (fx >= lo_u * z and fx < hi_u * z):
                continue
            y = R[1, 0] * p0 + R[1, 1] * p1 + R[1, 2] * p2
            y += t[1]
            fy = y * f_v
            if not (fy >= lo_v * z and fy < hi_v * z):
                continue
            inv_z = one / z
            col = min(max(np.int64(x * inv_z * f_u + c_u), 0), W - 1)
            row = min(max(np.int64(y * inv_z * f_v + c_v), 0), H - 1)
            pix = row * W + col
            k = i if identity else base[i]
            point_pixel[k] = pix
            point_depth[k] = z
            rng = np.sqrt(x * x + y * y + z * z)
            key = (np.int64(np.rint(rng * mm)) << _KEY_BITS) | k
            if key < zbuf[pix]:
                zbuf[pix] = key
                win_x[pix], win_y[pix], win_z[pix], win_r[pix] = x, y, z, rng
    hue_gain = np.float32(255.0 / HUE_RANGE_M)
    top, zero = np.float32(255.0), np.float32(0.0)
    for pix in range(W * H):
        if zbuf[pix] == _NO_KEY:
            continue
        k = zbuf[pix] & mask
        index[pix] = k
        inten = intensity[k]
        inten_img[pix] = inten
        stack[pix, 0] = np.uint8(min(max(win_z[pix] * hue_gain, zero), top))
        stack[pix, 1] = SATURATION
        stack[pix, 2] = np.uint8(min(np.sqrt(max(inten, zero)) * np.float32(VALUE_GAIN), top))
        stack[pix, 3] = win_x[pix]
        stack[pix, 4] = win_y[pix]
        stack[pix, 5] = win_z[pix]
        stack[pix, 6] = win_r[pix]


@numba.njit(cache=True, nogil=True)
def _hsv_bytes_kernel(stack, out):  # pragma: no cover (compiled)
    for r in range(stack.shape[0]):
        for c in range(stack.shape[1]):
            for ch in range(3):
                out[r, c, ch] = np.uint8(np.rint(stack[r, c, ch]))


def _hsv_bytes(stack: NDArray[np.float32]) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 HSV from the first three (float, possibly filled) channels of ``stack``."""
    out = np.empty(stack.shape[:2] + (3,), np.uint8)
    _hsv_bytes_kernel(stack, out)
    return out


def render_virtual_view(
    cloud: PointCloud,
    T_cam_cloud: NDArray,
    camera: PinholeCamera | None = None,
    min_depth_m: float = 0.1,
    fill: bool = True,
    cull: bool = False,
) -> VirtualView:
    """Render a cloud into the virtual camera; the nearest point wins each pixel.

    Args:
        cloud: N points in their own frame (map frame or sensor frame).
        T_cam_cloud: (4, 4) pose mapping the cloud's frame to the camera frame.
        camera: the pinhole camera (default 256 x 128, 90 x 45 deg).
        min_depth_m: points with camera z below this [m] are dropped (behind / at the lens).
        fill: apply the 3x3 fill of empty pixels to the range, xyz and colour images.
        cull: first keep only points in 4 m cells that meet the view frustum, using a cell
            grid built on the first call and cached per cloud object (worth it for a map
            rendered many times; results are identical).

    Returns:
        A :class:`VirtualView`. "Nearest" is by Euclidean range, quantised to 1 mm; ties go to
        the lower point index (a z-buffer of packed range/index keys, one compiled pass over
        the points).
    """
    cam = camera or PinholeCamera()
    H, W = cam.shape
    n = len(cloud)
    if n >= 1 << _KEY_BITS:
        raise ValueError(f"cloud has {n} points; at most {1 << _KEY_BITS} supported")
    point_pixel = np.full(n, -1, np.int64)
    point_depth = np.zeros(n, np.float32)
    index = np.full(H * W, -1, np.int64)
    # channels: H, S, V (as floats, for the fill), x, y, z (camera frame), range
    stack = np.zeros((H * W, 7), np.float32)
    inten_img = np.zeros(H * W, np.float32)
    if n:
        T = np.asarray(T_cam_cloud, dtype=np.float64)
        R, t = T[:3, :3].astype(np.float32), T[:3, 3].astype(np.float32)
        if cull:  # the frustum's cells are runs of the grid's points, read in place
            grid = _grid_of(cloud)
            xyz_t, runs, base = grid.xyz32_t, grid.candidates(T, cam, min_depth_m), grid.order
        else:
            xyz_t, runs, base = cloud.xyz32_t, np.array([[0, n]], np.int64), _NO_INDEX
        f32 = np.float32
        _zbuffer(xyz_t, runs, base, R, t, f32(cam.f_u), f32(cam.c_u), f32(cam.f_v), f32(cam.c_v),
                 W, H, f32(min_depth_m), cloud.intensity, point_pixel, point_depth, index,
                 stack, inten_img)
    valid = (index >= 0).reshape(H, W)
    stack = stack.reshape(H, W, 7)
    if fill and valid.any():
        # one 7-channel fill (HSV, xyz, range) shares the neighbour counts
        stack, filled = _fill_zero_empty(stack, valid)
    else:
        filled = valid.copy()
    hsv = _hsv_bytes(stack)
    xyz_img, rng_img = stack[..., 3:6], stack[..., 6]
    return VirtualView(
        camera=cam,
        index=index.reshape(H, W),
        valid=valid,
        filled=filled,
        range_m=rng_img,
        xyz_cam=xyz_img,
        intensity=inten_img.reshape(H, W),
        hsv=hsv,
        rgb=hsv_to_rgb(hsv) if filled.any() else np.zeros((H, W, 3), np.uint8),
        point_pixel=point_pixel,
        point_depth=point_depth,
    )
