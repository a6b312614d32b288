import numpy as np
from scipy.spatial import cKDTree

from lasersam.map_index import MapIndex, hash_buckets


def test_map_index_distance_exact_below_threshold():
    m = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    idx = MapIndex(m, 0.3)
    q = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.5, 0.0, 0.0], [10.0, 0.29, 0.0]])
    d = idx.distance(q)
    assert (d[[0, 1, 3]] <= 0.3).all() and np.isinf(d[2])
    assert np.isinf(MapIndex(np.zeros((0, 3)), 0.3).distance(q)).all()


def test_map_index_distance_equals_the_kd_tree_bit_for_bit():
    # exact on any CPU, not only here: both sides compute (dx*dx + dy*dy) + dz*dz and sqrt in
    # float64, correctly rounded, in that order (numba contracts no FMA without fastmath; the
    # scipy wheel's cKDTree is SSE2 code) and take the minimum, which rounding cannot reorder
    rng = np.random.default_rng(3)
    for trial in range(40):
        m = rng.uniform(-2, 2, (int(rng.integers(1, 300)), 3))
        if trial % 4 == 0:
            m = np.round(m, 1)  # duplicates and points on voxel faces
        th = float(rng.uniform(0.05, 1.0))
        idx, tree = MapIndex(m, th), cKDTree(m)
        q = np.vstack([rng.uniform(-3, 3, (200, 3)), m + rng.normal(0, th, m.shape)])
        d = idx.distance(q)
        ref = tree.query(q, distance_upper_bound=th)[0]
        # where the voxel shortcut answers, the value is its bound; elsewhere the tree's
        shortcut = d == idx.cell_m * np.sqrt(3.0)
        assert (ref[shortcut] <= th).all()
        assert np.array_equal(d[~shortcut], ref[~shortcut])
        for bound in (th / 3, th, 2 * th):  # exact below a bound (beyond th: the tree itself)
            assert np.array_equal(idx.distance(q, bound_m=bound),
                                  tree.query(q, distance_upper_bound=bound)[0])


def test_hash_buckets_group_equal_keys_in_input_order():
    keys = np.array([7, 3, 7, 9, 3, 7], np.int64)
    table, bucket, start, order, _ = hash_buckets(keys, 4)
    groups = [order[start[b]:start[b + 1]].tolist() for b in range(len(start) - 1)]
    assert groups == [[0, 2, 5], [1, 4], [3]]  # buckets numbered by first appearance
    assert sorted(table[table >= 0].tolist()) == [3, 7, 9]
