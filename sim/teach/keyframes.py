"""Teach keyframes stored compactly, one compressed blob per vertex, decoded on demand.

A keyframe (xyz (n,3) float32 sensor frame [m], intensity (n,) float32, instance (n,) int32)
becomes one blob (:func:`encode`) of byte planes (each array's bytes
regrouped by significance, which compresses far better than interleaved numbers), each array
one xz (LZMA) stream behind a small header.

Two codecs, chosen by ``quantum_m`` (the teach's ``record_quantum_m``):

- ``quantum_m > 0`` (quantised): each point as its voxel (the keyframe's own voxel grid of
  ``voxel_m``, whose keys the teach's voxel filter sorted, stored as flat-key differences) and
  its offset inside the voxel on a ``quantum_m`` grid; intensity as ``round(sqrt(I) * 16)``
  (uint16). Coordinates are off by at most ``quantum_m / 2`` and the virtual camera's value
  byte ``V = 15.5 sqrt(I)`` (:mod:`lasersam.views`) by at most 0.49 (so one level at most).
- ``quantum_m == 0`` (exact): the float32 arrays as they are.

Decoding is deterministic: the teach itself keeps only blobs and reads its keyframes back
through :func:`decode`, so a record just taught and the same record loaded from disk give the
same arrays bit for bit. :class:`KeyframeStore` holds the blobs (in memory, or as
``(offset, length)`` into a file read with ``os.pread``) and a small LRU of decoded keyframes
keyed by vertex, so memory does not grow with the route.
"""

from __future__ import annotations

import io
import lzma
import os
import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

SQRT_INTENSITY_STEPS = 16.0  # intensity stored as round(sqrt(I) * this) (quantised codec)
_U16_MAX = np.iinfo(np.uint16).max
LZMA_PRESET = 6  # xz level of each stream: ~10% smaller than deflate, decodes as fast

Keyframe = tuple[np.ndarray, np.ndarray, np.ndarray]  # xyz (n,3) f32, intensity f32, inst i32


def _planes(a: np.ndarray) -> np.ndarray:
    """(itemsize, n) uint8: the bytes of the flat array ``a`` grouped by significance."""
    a = np.ascontiguousarray(a).reshape(-1)
    return a.view(np.uint8).reshape(-1, a.itemsize).T.copy()


def _unplanes(p: np.ndarray, dtype: np.dtype | type) -> np.ndarray:
    """Inverse of :func:`_planes`: the flat array of ``dtype``."""
    return np.ascontiguousarray(p.T).view(dtype).reshape(-1)


def _varbytes(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed int64 differences as zigzag uint8 (255: escape) and the escaped ones as uint64.

    The voxel filter sorts a keyframe's points by flat voxel key, so most differences are small.
    """
    d = np.asarray(d, np.int64)
    u = ((d << 1) ^ (d >> 63)).astype(np.uint64)
    return np.minimum(u, 255).astype(np.uint8), u[u >= 255]


def _unvarbytes(small: np.ndarray, big: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_varbytes`: the int64 differences."""
    u = small.astype(np.uint64)
    u[small == 255] = big
    return (u >> np.uint64(1)).astype(np.int64) ^ -(u & np.uint64(1)).astype(np.int64)


_MAGIC = b"LSKF"


def _to_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """The arrays (names fixed by the codec) as one blob: a header, then one xz stream each."""
    parts = [lzma.compress(np.ascontiguousarray(a).tobytes(), format=lzma.FORMAT_XZ,
                           check=lzma.CHECK_NONE, preset=LZMA_PRESET) for a in arrays.values()]
    head = np.array([len(arrays), *[len(p) for p in parts]], np.uint32).tobytes()
    return _MAGIC + head + b"".join(parts)


def _from_bytes(blob: bytes, specs: dict[str, tuple[type, int]]) -> dict[str, np.ndarray]:
    """Inverse of :func:`_to_bytes`: name -> (dtype, rows) gives each (rows, -1) array."""
    if blob[:4] != _MAGIC:
        raise ValueError("not a keyframe blob")
    m = int(np.frombuffer(blob, np.uint32, 1, 4)[0])
    if m != len(specs):
        raise ValueError(f"keyframe blob holds {m} arrays, expected {len(specs)}")
    sizes = np.frombuffer(blob, np.uint32, m, 8).astype(np.int64)
    pos, out = 8 + 4 * m, {}
    for (name, (dtype, rows)), size in zip(specs.items(), sizes, strict=True):
        raw = lzma.decompress(blob[pos:pos + size], format=lzma.FORMAT_XZ)
        out[name] = np.frombuffer(raw, dtype).reshape(rows, -1)
        pos += size
    return out


def _base(key: np.ndarray, voxel_m: float, quantum_m: float) -> np.ndarray:
    """(n,3) int64 grid index of each voxel's low corner on the ``quantum_m`` grid."""
    return np.floor(key * (voxel_m / quantum_m)).astype(np.int64)


def encode(xyz: np.ndarray, intensity: np.ndarray, instance: np.ndarray, *,
           quantum_m: float, voxel_m: float) -> bytes:
    """One keyframe as a compressed blob (see the module docstring for the two codecs).

    xyz (n,3) sensor frame [m], intensity (n,) >= 0, instance (n,) int32 ids; ``quantum_m``
    (0: exact float32) and ``voxel_m`` (the voxel filter's edge) [m].
    """
    xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
    inten = np.asarray(intensity, np.float32).reshape(-1)
    inst = np.asarray(instance, np.int32).reshape(-1)
    if not len(xyz) == len(inten) == len(inst):
        raise ValueError(f"keyframe arrays disagree: {len(xyz)} xyz, {len(inten)} intensity, "
                         f"{len(inst)} instances")
    if quantum_m < 0 or voxel_m <= 0:
        raise ValueError(f"quantum_m must be >= 0 and voxel_m > 0, got {quantum_m}, {voxel_m}")
    if quantum_m == 0:
        return _to_bytes({"xyz": _planes(xyz.T), "inten": _planes(inten),
                          "inst": _planes(inst)})
    p = xyz.astype(np.float64)
    qi = np.round(p / quantum_m).astype(np.int64)
    key = np.floor(p / voxel_m).astype(np.int64)
    lo = key.min(axis=0) if len(key) else np.zeros(3, np.int64)
    span = (key.max(axis=0) - lo + 1) if len(key) else np.ones(3, np.int64)
    kk = key - lo
    flat = (kk[:, 0] * span[1] + kk[:, 1]) * span[2] + kk[:, 2]
    off = qi - _base(key, voxel_m, quantum_m)
    if len(off) and (off.min() < -(2**15) or off.max() >= 2**15):
        raise ValueError(f"voxel_m / quantum_m = {voxel_m / quantum_m:g} is too fine a grid")
    if len(flat) and float(np.prod(span.astype(np.float64))) >= 2.0**62:
        raise ValueError(f"keyframe spans {span.tolist()} voxels of {voxel_m} m: too large")
    small, big = _varbytes(np.diff(flat, prepend=0))
    s = np.round(np.sqrt(np.maximum(inten.astype(np.float64), 0.0)) * SQRT_INTENSITY_STEPS)
    if len(s) and s.max() > _U16_MAX:
        raise ValueError(f"intensity {float(inten.max()):g} too large for the quantised codec")
    return _to_bytes({"lo_span": np.concatenate([lo, span]).astype(np.int64),
                      "dkey": small, "dkey_big": _planes(big),
                      "off": _planes(off.T.astype(np.int16)),
                      "inten": _planes(s.astype(np.uint16)), "inst": _planes(inst)})


def decode(blob: bytes, *, quantum_m: float, voxel_m: float) -> Keyframe:
    """The keyframe of :func:`encode`: xyz (n,3) float32, intensity (n,) float32, (n,) int32."""
    if quantum_m == 0:
        z = _from_bytes(blob, {"xyz": (np.uint8, 4), "inten": (np.uint8, 4),
                               "inst": (np.uint8, 4)})
        xyz = _unplanes(z["xyz"], np.float32).reshape(3, -1).T.copy()
        return xyz, _unplanes(z["inten"], np.float32), _unplanes(z["inst"], np.int32)
    z = _from_bytes(blob, {"lo_span": (np.int64, 1), "dkey": (np.uint8, 1),
                           "dkey_big": (np.uint8, 8), "off": (np.uint8, 2),
                           "inten": (np.uint8, 2), "inst": (np.uint8, 4)})
    inst = _unplanes(z["inst"], np.int32)
    lo, span = z["lo_span"][0, :3], z["lo_span"][0, 3:]
    flat = np.cumsum(_unvarbytes(z["dkey"][0], _unplanes(z["dkey_big"], np.uint64)))
    off = _unplanes(z["off"], np.int16).reshape(3, -1).T.astype(np.int64)
    s = _unplanes(z["inten"], np.uint16).astype(np.float64)
    key = np.stack([flat // (span[1] * span[2]), (flat // span[2]) % span[1], flat % span[2]],
                   axis=1) + lo
    qi = _base(key, voxel_m, quantum_m) + off
    xyz = (qi * quantum_m).astype(np.float32).reshape(-1, 3)
    return xyz, ((s / SQRT_INTENSITY_STEPS) ** 2).astype(np.float32), inst


class KeyframeStore:
    """Per-vertex keyframe blobs and an LRU of decoded keyframes (thread-safe).

    blobs: the blobs in vertex order (in memory), or None with ``path`` and ``blob_offsets``
    (K+1,) int64: vertex k's blob is bytes ``blob_offsets[k]:blob_offsets[k+1]`` of the file,
    read when first needed. ``cache_size`` decoded keyframes are kept (least recently used
    evicted); :meth:`prefetch` decodes keyframes ahead on one worker thread.
    """

    def __init__(self, *, quantum_m: float, voxel_m: float, blobs: Sequence[bytes] | None = None,
                 path: str | Path | None = None, blob_offsets: np.ndarray | None = None,
                 cache_size: int = 16) -> None:
        if (blobs is None) == (path is None):
            raise ValueError("give either blobs or a path with blob_offsets")
        self.quantum_m, self.voxel_m = float(quantum_m), float(voxel_m)
        self._blobs = None if blobs is None else list(blobs)
        self.path = None if path is None else Path(path)
        if self._blobs is not None:
            sizes = [len(b) for b in self._blobs]
            self.blob_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        else:
            if blob_offsets is None:
                raise ValueError("a file store needs blob_offsets")
            self.blob_offsets = np.asarray(blob_offsets, np.int64).reshape(-1)
        self.cache_size = max(1, int(cache_size))
        self._cache: OrderedDict[int, Keyframe] = OrderedDict()
        self._lock = threading.Lock()
        self._pending: dict[int, Future[Keyframe]] = {}
        self._pool: ThreadPoolExecutor | None = None

    def __len__(self) -> int:
        return len(self.blob_offsets) - 1

    @property
    def nbytes(self) -> int:
        """Total size of the blobs [bytes]."""
        return int(self.blob_offsets[-1])

    def blob(self, k: int) -> bytes:
        """Vertex k's blob (from memory or read from the file)."""
        if self._blobs is not None:
            return self._blobs[k]
        a, b = int(self.blob_offsets[k]), int(self.blob_offsets[k + 1])
        assert self.path is not None
        fd = os.open(self.path, os.O_RDONLY)
        try:
            data = os.pread(fd, b - a, a)
        finally:
            os.close(fd)
        if len(data) != b - a:
            raise OSError(f"{self.path}: truncated (vertex {k}'s keyframe)")
        return data

    def _decode(self, k: int) -> Keyframe:
        kf = decode(self.blob(k), quantum_m=self.quantum_m, voxel_m=self.voxel_m)
        for a in kf:
            a.flags.writeable = False
        with self._lock:
            self._cache[k] = kf
            self._cache.move_to_end(k)
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
            self._pending.pop(k, None)
        return kf

    def __getitem__(self, k: int) -> Keyframe:
        """Vertex k's keyframe, decoded (kept in the LRU); read-only arrays."""
        if not 0 <= k < len(self):
            raise IndexError(f"keyframe {k} out of range [0, {len(self)})")
        with self._lock:
            if k in self._cache:
                self._cache.move_to_end(k)
                return self._cache[k]
            pending = self._pending.get(k)
        if pending is not None:
            return pending.result()
        return self._decode(k)

    def prefetch(self, ks: Iterable[int]) -> None:
        """Decode these keyframes on a worker thread (those not cached or on their way)."""
        with self._lock:
            todo = [k for k in ks if 0 <= k < len(self) and k not in self._cache
                    and k not in self._pending]
            if not todo:
                return
            if self._pool is None:
                self._pool = ThreadPoolExecutor(1, thread_name_prefix="keyframes")
            for k in todo:
                self._pending[k] = self._pool.submit(self._decode, k)

    def write(self, fh: io.BufferedIOBase) -> None:
        """Write every blob in vertex order to the open binary file ``fh``."""
        for k in range(len(self)):
            fh.write(self.blob(k))
