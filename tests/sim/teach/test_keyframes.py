"""Compact keyframe blobs and the windowed teach record: hand-rounded values, LRU, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.teach.keyframes import KeyframeStore, decode, encode
from sim.teach.record import KEYFRAMES_FILE, SUBMAP_CACHE, TeachRecord, TeachRecordError


def _cloud(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-80, 80, (n, 3)).astype(np.float32)
    return xyz, rng.uniform(0, 4000, n).astype(np.float32), rng.integers(-3, 9, n).astype(np.int32)


def test_exact_codec_is_lossless() -> None:
    xyz, inten, inst = _cloud(500)
    got = decode(encode(xyz, inten, inst, quantum_m=0.0, voxel_m=0.1), quantum_m=0.0, voxel_m=0.1)
    for a, b in zip(got, (xyz, inten, inst), strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def test_quantised_codec_by_hand() -> None:
    xyz = np.array([[0.123, -0.456, 1.0], [-7.0, 2.004, 0.05]], np.float32)
    inten = np.array([100.0, 2.0], np.float32)
    blob = encode(xyz, inten, np.array([4, 0]), quantum_m=0.01, voxel_m=0.1)
    p, i, n = decode(blob, quantum_m=0.01, voxel_m=0.1)
    # coordinates to the nearest centimetre: 12.3 -> 12, -45.6 -> -46, 200.4 -> 200, 5 -> 5
    np.testing.assert_allclose(p, [[0.12, -0.46, 1.0], [-7.0, 2.0, 0.05]], atol=1e-6)
    # intensity as round(sqrt(I) * 16): 100 -> 160 -> 100 exactly; 2 -> 22.63 -> 23 -> 2.0664...
    assert i.tolist() == [100.0, (23 / 16) ** 2] and n.tolist() == [4, 0]


def test_quantised_codec_error_bound_and_order() -> None:
    xyz, inten, inst = _cloud(3000, seed=1)  # not in voxel order: the order is kept anyway
    p, i, n = decode(encode(xyz, inten, inst, quantum_m=0.01, voxel_m=0.1), quantum_m=0.01,
                     voxel_m=0.1)
    assert np.abs(p - xyz).max() <= 0.005 + 1e-5 and np.array_equal(n, inst)
    v = lambda x: np.minimum(np.sqrt(x) * 15.5, 255)  # noqa: E731 - the camera's value byte
    assert np.abs(v(i) - v(inten)).max() <= 0.49
    # decoding what was decoded and encoded again changes nothing
    again = decode(encode(p, i, n, quantum_m=0.01, voxel_m=0.1), quantum_m=0.01, voxel_m=0.1)
    assert all(np.array_equal(a, b) for a, b in zip(again, (p, i, n), strict=True))


@pytest.mark.parametrize("quantum", [0.0, 0.01])
def test_empty_keyframe(quantum: float) -> None:
    p, i, n = decode(encode(np.zeros((0, 3)), np.zeros(0), np.zeros(0), quantum_m=quantum,
                            voxel_m=0.1), quantum_m=quantum, voxel_m=0.1)
    assert p.shape == (0, 3) and i.shape == (0,) and n.shape == (0,)


def test_store_keeps_a_window_and_prefetches() -> None:
    blobs = [encode(*_cloud(50, seed=k), quantum_m=0.01, voxel_m=0.1) for k in range(6)]
    store = KeyframeStore(quantum_m=0.01, voxel_m=0.1, blobs=blobs, cache_size=2)
    for k in (0, 1, 2):
        store[k]
    assert list(store._cache) == [1, 2]  # 0 evicted, least recently used
    store.prefetch([4])
    xyz = store[4][0]
    assert np.array_equal(xyz, decode(blobs[4], quantum_m=0.01, voxel_m=0.1)[0])
    assert not xyz.flags.writeable
    with pytest.raises(IndexError):
        store[6]


def _record(k: int, quantum: float) -> TeachRecord:
    poses = np.stack([np.eye(4)] * k)
    poses[:, 0, 3] = np.arange(k, dtype=float)
    frames = [_cloud(200, seed=j) for j in range(k)]
    return TeachRecord.from_parts(poses, np.eye(4), [(x, i) for x, i, _ in frames],
                                  np.zeros((2, 2)), np.zeros((2, 2)),
                                  {"submap_neighbours": 1, "submap_voxel_m": 0.5,
                                   "record_quantum_m": quantum}, [n for _, _, n in frames])


def test_loaded_record_reads_keyframes_by_window(tmp_path: Path) -> None:
    rec = _record(20, 0.01)
    rec.save(tmp_path / "t")
    back = TeachRecord.load(tmp_path / "t")
    assert not back.store._cache  # nothing decoded at load
    first = [a.copy() for a in (*back.submap(0), back.submap_instances(0))]
    back.submap(10)  # keyframes 9..11 (and the prefetch 12..15 ahead), not the rest
    # which of them are still decoded depends on when the prefetch thread's ones arrive (least
    # recently used evicted): only the bound and what was never asked for are fixed
    cached = set(back.store._cache)
    assert 19 not in cached and len(cached) <= back.store.cache_size
    for k in range(20):  # the window slides: submaps evicted, rebuilt identical
        for a, b in zip(back.submap(k), rec.submap(k), strict=True):
            assert np.array_equal(a, b)
        assert len(back._submaps._maps) <= SUBMAP_CACHE
    again = (*back.submap(0), back.submap_instances(0))
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert back.nbytes_stored == (tmp_path / "t" / KEYFRAMES_FILE).stat().st_size


def test_truncated_keyframes_file_is_refused(tmp_path: Path) -> None:
    _record(3, 0.0).save(tmp_path / "t")
    f = tmp_path / "t" / KEYFRAMES_FILE
    f.write_bytes(f.read_bytes()[:-10])
    with pytest.raises(TeachRecordError, match="keyframes.bin is missing or truncated"):
        TeachRecord.load(tmp_path / "t")


def test_quantum_from_the_manifest() -> None:
    pts = np.array([[1.234, 0.0, 0.0]])
    exact = TeachRecord.from_parts(np.eye(4)[None], np.eye(4), [(pts, np.ones(1))],
                                   np.zeros((2, 2)), np.zeros((2, 2)),
                                   {"submap_neighbours": 0, "submap_voxel_m": 0.1})
    assert exact.keyframe(0)[0][0, 0] == np.float32(1.234)  # no record_quantum_m: exact
    coarse = TeachRecord.from_parts(np.eye(4)[None], np.eye(4), [(pts, np.ones(1))],
                                    np.zeros((2, 2)), np.zeros((2, 2)),
                                    {"submap_neighbours": 0, "submap_voxel_m": 0.1,
                                     "record_quantum_m": 0.05})
    assert coarse.keyframe(0)[0][0, 0] == np.float32(1.25)  # 24.68 -> 25 steps of 5 cm
