"""Weather pre-filters (DROR, LIOR, DLIOR) on hand-made clouds, and a cone in the rain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.robot.declutter import (
    FILTERS,
    BeamGeometry,
    Declutter,
    DeclutterParams,
    clutter_mask,
    radius_outliers,
)

# 32 rings over 31 * 0.354 deg (alpha_v = alpha_h's 0.00614 rad), 1024 columns
GEOM = BeamGeometry(32, 1024, 31 * 2 * math.pi / 1024)
ALPHA = 2 * math.pi / 1024


def _cloud(cells: list[tuple[int, int, float]], intensity: float = 100.0):
    """(ring, column, range) cells -> ring, column, xyz (sensor frame), range, intensity."""
    ring = np.array([c[0] for c in cells], np.int16)
    col = np.array([c[1] for c in cells], np.int16)
    r = np.array([c[2] for c in cells], np.float32)
    el = (ring - (GEOM.beams - 1) / 2) * GEOM.alpha_v
    az = col * ALPHA
    xyz = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
    return ring, col, xyz.astype(np.float32), r, np.full(len(r), intensity, np.float32)


def _patch(ring0: int, col0: int, r: float, n: int = 5) -> list[tuple[int, int, float]]:
    return [(ring0 + i, (col0 + j) % GEOM.columns, r) for i in range(n) for j in range(n)]


def test_dror_removes_an_isolated_point_and_keeps_a_dense_patch() -> None:
    # at 3 m: radius max(0.04, 3 * 3 * 0.00614) = 0.0552 m; the patch's cell spacing is
    # 3 * 0.00614 = 0.0184 m, so even a corner has 3 neighbours (0.0184, 0.0184, 0.026 m)
    cells = _patch(10, 100, 3.0) + [(20, 500, 3.0)]
    out = clutter_mask("dror", *_cloud(cells), GEOM, DeclutterParams())
    assert out.tolist() == [False] * 25 + [True]


def test_dror_needs_k_neighbours_a_pair_is_removed() -> None:
    # two adjacent returns at 2 m (0.0123 m apart): one neighbour each, k_min 3 -> both go;
    # with k_min 1 both stay
    cells = [(5, 10, 2.0), (5, 11, 2.0)]
    assert clutter_mask("dror", *_cloud(cells), GEOM, DeclutterParams()).tolist() == [True, True]
    assert not clutter_mask("dror", *_cloud(cells), GEOM, DeclutterParams(k_min=1)).any()


def test_dror_keeps_a_sparse_far_surface_that_plain_ror_strips() -> None:
    # a line along one ring at 9 m, every other column: spacing 2 * 9 * 0.00614 = 0.11 m.
    # ROR (fixed 0.04 m) finds no neighbour; DROR's radius is 3 * 9 * 0.00614 = 0.166 m: the
    # two on each side (0.11 and 0.22 m: one each side within) -> interior points have 2, so
    # with k_min 2 all interior points stay
    cells = [(8, c, 9.0) for c in range(0, 40, 2)]
    p = DeclutterParams(k_min=2)
    cloud = _cloud(cells)
    ror = radius_outliers(*cloud[:4], np.ones(len(cells), bool), GEOM, beta=0.0,
                          r_min_m=0.04, k_min=2)
    dror = clutter_mask("dror", *cloud, GEOM, p)
    assert ror.all()
    assert dror.tolist() == [True] + [False] * (len(cells) - 2) + [True]  # the ends: 1 each


def test_dror_search_wraps_around_the_columns() -> None:
    cells = _patch(10, 1022, 3.0)  # columns 1022, 1023, 0, 1, 2
    assert not clutter_mask("dror", *_cloud(cells), GEOM, DeclutterParams()).any()


def test_far_returns_are_never_removed() -> None:
    cells = [(3, 3, 12.0), (20, 200, 4.0)]
    assert clutter_mask("dror", *_cloud(cells), GEOM, DeclutterParams()).tolist() == [False, True]


def test_lior_removes_weak_isolated_points_only() -> None:
    # two isolated points at 3 m: a weak one (5 counts) goes, a bright one (100) stays (LIOR);
    # DROR, blind to intensity, removes both
    ring, col, xyz, r, inten = _cloud([(10, 100, 3.0), (20, 500, 3.0)])
    inten[0] = 5.0
    p = DeclutterParams(intensity_max=20.0)
    assert clutter_mask("lior", ring, col, xyz, r, inten, GEOM, p).tolist() == [True, False]
    assert clutter_mask("dlior", ring, col, xyz, r, inten, GEOM, p).tolist() == [True, False]
    assert clutter_mask("dror", ring, col, xyz, r, inten, GEOM, p).tolist() == [True, True]


def test_weak_points_in_a_dense_patch_stay() -> None:
    ring, col, xyz, r, inten = _cloud(_patch(10, 100, 3.0))
    inten[:] = 5.0  # all weak, all with neighbours
    for m in ("lior", "dlior", "dror"):
        assert not clutter_mask(m, ring, col, xyz, r, inten, GEOM, DeclutterParams()).any(), m


def test_dlior_keeps_a_grazing_surface_whose_neighbours_jump_in_range() -> None:
    # ground seen at a grazing angle along ring 8: columns 100-110 at 3.0, 3.3, ... 6.0 m, weak
    # (20 counts). Neighbours are ~0.3 m apart, beyond DROR's radius (3 * r * 0.00614 <= 0.11
    # m), so DROR and DLIOR without the line test remove them all. Each interior return lies
    # on the segment between its ring neighbours (its midpoint within 0.005 m, the rays' 0.006
    # rad spread), so DLIOR keeps them; the two ends have one neighbour and go.
    cells = [(8, c, 3.0 + 0.3 * (c - 100)) for c in range(100, 111)]
    ring, col, xyz, r, inten = _cloud(cells, intensity=20.0)
    p = DeclutterParams(intensity_max=60.0)
    assert clutter_mask("dlior", ring, col, xyz, r, inten, GEOM, p).tolist() == (
        [True] + [False] * 9 + [True])
    off = DeclutterParams(intensity_max=60.0, grazing_line=-1.0)
    assert clutter_mask("dlior", ring, col, xyz, r, inten, GEOM, off).all()
    assert clutter_mask("dror", ring, col, xyz, r, inten, GEOM, p).all()  # DROR as published


def test_dlior_line_test_also_runs_across_the_rings() -> None:
    # the same grazing ground down one column (rings 4-12 of column 300): kept but the ends
    cells = [(k, 300, 3.0 + 0.3 * (k - 4)) for k in range(4, 13)]
    out = clutter_mask("dlior", *_cloud(cells, intensity=20.0), GEOM, DeclutterParams())
    assert out.tolist() == [True] + [False] * 7 + [True]


def test_dlior_removes_a_flake_in_front_of_its_neighbours() -> None:
    # a weak flake at 2 m in ring 8, column 200, with a wall 4 m behind it (its ring and column
    # neighbours at 6 m, bright): it lies 4 m in front of their midpoint, far outside 0.25 *
    # 0.074 + 0.04 m; and a flake 1.5 m in front of a grazing line (neighbours 3.3, 3.9 m,
    # 0.6 m apart: 0.19 m allowed) goes too
    wall = [(k, c, 6.0) for k in range(6, 11) for c in range(198, 203) if (k, c) != (8, 200)]
    ring, col, xyz, r, inten = _cloud(wall + [(8, 200, 2.0)])
    inten[-1] = 20.0
    assert clutter_mask("dlior", ring, col, xyz, r, inten, GEOM, DeclutterParams())[-1]
    line = [(20, 600, 3.3), (20, 601, 2.1), (20, 602, 3.9)]
    out = clutter_mask("dlior", *_cloud(line, intensity=20.0), GEOM, DeclutterParams())
    assert out[1]


def test_unknown_method_is_one_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown declutter method 'median'"):
        clutter_mask("median", *_cloud([(1, 1, 1.0)]), GEOM, DeclutterParams())


def test_health_is_the_removed_share_of_near_returns() -> None:
    class S:  # the scan fields the health figure reads
        range = np.array([1.0, 2.0, 3.0, 20.0])

    d = Declutter("dror", GEOM, DeclutterParams(max_range_m=10.0))
    assert d.health(S, np.array([True, False, False, False])) == pytest.approx(1 / 3)
    S.range = np.array([20.0])
    assert d.health(S, np.array([False])) == 0.0


@pytest.fixture(scope="module")
def cone_in_rain():
    """One real scan (Embree LiDAR, 64 x 512) of a cone 3 m ahead in heavy rain."""
    from sim.config import parse_scenario
    from sim.sensors.lidar import Lidar
    from sim.world.build import build_world

    sc = parse_scenario({
        "name": "cone_rain", "seed": 4,
        "world": {"extent_m": [30.0, 20.0]},
        "route": {"waypoints": [[-4.0, 0.0], [6.0, 0.0]]},
        "lidar": {"beams": 64, "columns": 512},
        "weather": {"kind": "rain", "returns_per_scan": 3000, "max_range_m": 6.0},
        "changes": [{"type": "cone", "along": [3.0, 0.0]}],
    })
    world = build_world(sc, "repeat")
    lidar = Lidar(world, sc.lidar, np.random.default_rng(0))
    T = lidar.T_world_sensor_now()
    scan = lidar.scan(T, T, float(world.data.time))
    geom = BeamGeometry(sc.lidar.beams, sc.lidar.columns, math.radians(
        sc.lidar.elevation_max_deg - sc.lidar.elevation_min_deg))
    return scan, geom


@pytest.mark.parametrize("method", [m for m in FILTERS if m not in ("none", "isolated")])
def test_a_cone_in_the_rain_keeps_its_points(cone_in_rain, method) -> None:
    from sim.world.types import CLASS_ID

    scan, geom = cone_in_rain
    cone = scan.changed
    clutter = scan.cls == CLASS_ID["clutter"]
    assert cone.sum() > 30 and clutter.sum() > 1000
    out = clutter_mask(method, scan.ring, scan.column, scan.xyz, scan.range, scan.intensity,
                       geom, DeclutterParams())
    if method == "dror":  # blind to intensity: a few of the cone's sparse edge returns go
        assert (out & cone).sum() <= 0.05 * cone.sum()
    else:  # the cone is bright: its returns are never candidates
        assert not (out & cone).any()
    assert out[clutter].mean() > 0.95  # and the droplets go
