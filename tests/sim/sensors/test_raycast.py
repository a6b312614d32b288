"""Ray casting: Embree mirror vs hand-computed distances and vs MuJoCo's mj_multiRay."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scenario_factories import LinearMover

from sim.sensors.raycast import (
    SAGITTA_M,
    EmbreeCaster,
    MujocoCaster,
    RaycastError,
    RayHits,
    TimeGroups,
    agreement_mask,
    make_caster,
    mirror_geoms,
    open3d_caster,
    segments_for_radius,
)
from sim.world.types import GeomLabels

# the triangle-mirror backends (same contract as EmbreeCaster); open3d is an optional extra
MIRRORS = ["embree", pytest.param("open3d", marks=pytest.mark.skipif(
    not open3d_caster.available(), reason="open3d not installed (pip install open3d-cpu)"))]

PRIMITIVES_XML = """
<mujoco>
  <asset>
    <hfield name="hf" nrow="40" ncol="50" size="20 16 1.2 0.5"/>
    <mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/>
  </asset>
  <worldbody>
    <geom name="ground" type="hfield" hfield="hf" pos="0 0 -0.6"/>
    <geom name="floor" type="plane" size="30 30 1" pos="0 0 -2"/>
    <geom name="box" type="box" size="0.5 1.0 0.8" pos="6 0 0.8" euler="0 0 30"/>
    <geom name="sphere" type="sphere" size="0.7" pos="-5 4 1"/>
    <geom name="capsule" type="capsule" size="0.25 0.8" pos="0 -7 1.2" euler="60 0 0"/>
    <geom name="cylinder" type="cylinder" size="0.3 1.5" pos="-6 -5 1.5"/>
    <geom name="ellipsoid" type="ellipsoid" size="1.5 0.8 0.6" pos="8 7 1.5" euler="0 20 40"/>
    <geom name="trunk" type="cylinder" size="0.2 3" pos="-9 1 3"/>
    <geom name="crown" type="ellipsoid" size="1.8 1.8 2.0" pos="-9 1 7"/>
    <geom name="mesh" type="mesh" mesh="tet" pos="3 5 0.5"/>
  </worldbody>
</mujoco>
"""


def _model(xml: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return model, data


def _primitives() -> tuple[mujoco.MjModel, mujoco.MjData, GeomLabels]:
    model, data = _model(PRIMITIVES_XML)
    nr, nc = model.hfield_nrow[0], model.hfield_ncol[0]
    yy, xx = np.mgrid[0:nr, 0:nc]
    model.hfield_data[:] = (0.5 + 0.3 * np.sin(xx / 5.0) * np.cos(yy / 4.0)).ravel()
    return model, data, GeomLabels.empty(model.ngeom)


def _fan(origin: np.ndarray, n_az: int, n_el: int, el_range: tuple[float, float]) -> tuple:
    az = np.linspace(-np.pi, np.pi, n_az, endpoint=False)
    el = np.deg2rad(np.linspace(*el_range, n_el))
    d = np.stack([np.cos(el)[:, None] * np.cos(az), np.cos(el)[:, None] * np.sin(az),
                  np.broadcast_to(np.sin(el)[:, None], (n_el, n_az))], -1).reshape(-1, 3)
    return np.broadcast_to(origin, d.shape).copy(), d


def test_box_wall_distance_and_normal_by_hand() -> None:
    model, data = _model('<mujoco><worldbody><geom type="box" size="0.1 5 5" pos="10 0 0"/>'
                         '</worldbody></mujoco>')
    labels = GeomLabels.empty(model.ngeom)
    ang = np.deg2rad([-20.0, 0.0, 15.0])
    dirs = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], 1)
    origins = np.zeros((3, 3))
    expected = 9.9 / np.cos(ang)  # the wall's near face is at x = 9.9
    for caster in (EmbreeCaster(model, data, labels), MujocoCaster(model, data, labels)):
        hits = caster.cast(origins, dirs, 100.0)
        np.testing.assert_allclose(hits.distance, expected, atol=1e-4)
        assert hits.geom.tolist() == [0, 0, 0]
        np.testing.assert_allclose(hits.normal, np.tile([-1.0, 0.0, 0.0], (3, 1)), atol=1e-5)
    # beyond max range = miss
    far = EmbreeCaster(model, data, labels).cast(origins, dirs, 9.0)
    assert np.all(np.isinf(far.distance)) and np.all(far.geom == -1)


def test_segments_keep_sagitta_below_bound() -> None:
    for r in (0.05, 0.3, 1.0, 2.4):
        n = segments_for_radius(r)
        assert r * (1 - math.cos(math.pi / n)) <= SAGITTA_M + 1e-12 or n == 160


def test_hfield_heights_match_mujoco_vertical_rays() -> None:
    model, data, labels = _primitives()
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ground")
    rng = np.random.default_rng(0)
    xy = rng.uniform([-19.5, -15.5], [19.5, 15.5], (300, 2))  # inside the hfield
    origins = np.column_stack([xy, np.full(300, 5.0)])
    dirs = np.tile([0.0, 0.0, -1.0], (300, 1))
    ids = [gid]
    caster = EmbreeCaster(model, data, labels, geom_ids=ids)
    e = caster.cast(origins, dirs, 50.0)
    ref = np.array([mujoco.mj_rayHfield(model, data, gid, o, d) for o, d in zip(origins, dirs,
                                                                               strict=True)])
    np.testing.assert_allclose(e.distance, ref, atol=2e-4)
    # hand check at a grid vertex: height = pos_z + data * size[2]
    nc = model.hfield_ncol[0]
    r, c = 10, 20
    x = -20 + 40 * c / (nc - 1)
    y = -16 + 32 * r / (model.hfield_nrow[0] - 1)
    h = -0.6 + model.hfield_data[r * nc + c] * 1.2
    one = caster.cast(
        np.array([[x, y, 5.0]]), np.array([[0.0, 0.0, -1.0]]), 50.0)
    assert one.distance[0] == pytest.approx(5.0 - h, abs=2e-4)
    assert e.normal[:, 2].min() > 0.5  # faces up, like MuJoCo's hfield normal


@pytest.mark.parametrize("backend", MIRRORS)
def test_embree_agrees_with_mujoco_on_generated_scene(backend: str) -> None:
    model, data, labels = _primitives()
    origins, dirs = [], []
    for o in ([0.0, 0.0, 1.5], [-3.0, 2.0, 2.0], [4.0, 3.0, 1.0]):
        oo, dd = _fan(np.array(o), 360, 24, (-30.0, 40.0))
        origins.append(oo)
        dirs.append(dd)
    origins, dirs = np.vstack(origins), np.vstack(dirs)
    e = make_caster(backend, model, data, labels).cast(origins, dirs, 60.0)
    m = MujocoCaster(model, data, labels).cast(origins, dirs, 60.0)
    agree = agreement_mask(e, m, 0.01)
    close = agree & (e.geom >= 0)
    assert agree.mean() >= 0.995
    # hand-made disagreement: 1.5 cm off fails, 0.5 cm off passes
    shifted = RayHits(m.distance + 0.015, m.geom, m.normal)
    assert not agreement_mask(shifted, m)[m.geom >= 0].any()
    assert agreement_mask(RayHits(m.distance + 0.005, m.geom, m.normal), m).all()
    # every primitive type is actually hit by the test rays
    assert set(model.geom_type[m.geom[m.geom >= 0]]) >= {1, 2, 3, 4, 5, 6, 7}
    same = close & (e.geom == m.geom)
    assert same.sum() >= 0.99 * close.sum()
    dots = np.einsum("ij,ij->i", e.normal[close], m.normal[close])
    assert np.median(dots) > 0.999  # same outward normals


def test_invisible_geoms_are_not_hit() -> None:
    model, data = _model('<mujoco><worldbody><geom name="a" type="box" size="0.1 5 5" '
                         'pos="5 0 0"/><geom name="b" type="box" size="0.1 5 5" pos="10 0 0" '
                         'rgba="1 1 1 0"/></worldbody></mujoco>')
    labels = GeomLabels.empty(model.ngeom)
    labels.lidar_visible[0] = False
    o, d = np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]])
    for backend in ("embree", "mujoco"):
        hits = make_caster(backend, model, data, labels).cast(o, d, 100.0)
        # a is hidden; b is transparent in MuJoCo but LiDAR-visible: both backends see it
        assert hits.geom[0] == 1 and hits.distance[0] == pytest.approx(9.9, abs=1e-4)




def test_mover_is_cast_at_each_rays_time() -> None:
    model, data = _model('<mujoco><worldbody><body name="p" mocap="true" pos="10 0 0">'
                         '<geom type="box" size="0.2 3 3"/></body></worldbody></mujoco>')
    labels = GeomLabels.empty(model.ngeom)
    labels.moving[0] = True
    mover = LinearMover(1, np.array([0]), np.array([10.0, 0, 0]), np.array([-2.0, 0, 0]))
    o = np.zeros((4, 3))
    d = np.tile([1.0, 0.0, 0.0], (4, 1))
    t = np.array([0.0, 0.5, 1.0, 2.0])
    expected = 10.0 - 2.0 * t - 0.2
    for backend in ("embree", "open3d", "mujoco"):
        if backend == "open3d" and not open3d_caster.available():
            continue  # covered by the parametrized tests' skip
        hits = make_caster(backend, model, data, labels, [mover]).cast(o, d, 50.0, times=t)
        np.testing.assert_allclose(hits.distance, expected, atol=1e-4)
        assert np.all(hits.geom == 0)
    # without a mover object the moving geom is rejected with a clear error
    with pytest.raises(RaycastError, match="moving"):
        EmbreeCaster(model, data, labels)


@pytest.mark.parametrize("backend", MIRRORS)
def test_near_origins_only_skip_work_and_threads_change_nothing(monkeypatch,
                                                                backend: str) -> None:
    # a box walking past a fan of rays fired in 64 time groups from two origins
    model, data = _model('<mujoco><worldbody><geom type="plane" size="50 50 1" pos="0 0 -1"/>'
                         '<body name="p" mocap="true" pos="6 0 0">'
                         '<geom type="box" size="0.3 0.3 1"/></body></worldbody></mujoco>')
    labels = GeomLabels.empty(model.ngeom)
    labels.moving[1] = True
    mover = LinearMover(1, np.array([1]), np.array([6.0, -3.0, 0]), np.array([0.0, 6.0, 0]))
    o, d = _fan(np.zeros(3), 256, 16, (-20.0, 10.0))
    group = np.tile(np.arange(256) // 4, 16)
    origins = np.stack([np.zeros(64), np.linspace(0.0, 0.004, 64), np.zeros(64)], -1)
    o = origins[group]
    times = np.linspace(0.0, 1.0, 64)
    plain = TimeGroups(times, group)
    near = TimeGroups(times, group, near_origins=origins)
    monkeypatch.setattr("sim.sensors.raycast.parallel.CHUNK_RAYS", 700)
    ref = EmbreeCaster(model, data, labels, [mover], threads=1).cast(o, d, 50.0, groups=plain)
    assert np.count_nonzero(ref.geom == 1) > 20  # the box is hit at several times
    for threads, groups in ((1, near), (2, plain), (3, near)):
        # every backend and thread count gives Embree's one-thread scan bit for bit: distances
        # and normals are finished from the face id by the same numpy code, threads and the
        # cone only split or skip work; open3d (another Embree build, its own ISA choice) could
        # differ only by reporting another face at a tie, and coplanar faces here share their
        # exact plane (axis-aligned box, flat ground), so only an exact edge hit could show it
        got = make_caster(backend, model, data, labels, [mover], threads=threads).cast(
            o, d, 50.0, groups=groups)
        for a, b in zip((got.distance, got.geom, got.normal), (ref.distance, ref.geom,
                                                               ref.normal), strict=True):
            np.testing.assert_array_equal(a, b)


def test_mirror_geoms_shapes_and_owner_ids() -> None:
    model, data, _ = _primitives()
    v, f, g = mirror_geoms(model, data, [2, 3])
    assert v.dtype == np.float32 and f.dtype == np.int32 and g.dtype == np.int32
    assert v.shape[1] == 3 and f.shape[1] == 3 and len(g) == len(f)
    assert set(g.tolist()) == {2, 3}
    assert f.max() < len(v)
    box = v[f[g == 2].ravel()]
    centre = data.geom_xpos[2]
    R = data.geom_xmat[2].reshape(3, 3)
    np.testing.assert_allclose(np.abs((box - centre) @ R).max(0), [0.5, 1.0, 0.8], atol=1e-5)


def test_bad_rays_raise_clear_errors() -> None:
    model, data, labels = _primitives()
    caster = EmbreeCaster(model, data, labels)
    with pytest.raises(RaycastError, match=r"\(N,3\)"):
        caster.cast(np.zeros((3, 2)), np.zeros((3, 2)), 10.0)
    with pytest.raises(RaycastError, match="zero"):
        caster.cast(np.zeros((1, 3)), np.zeros((1, 3)), 10.0)
    with pytest.raises(RaycastError, match="times"):
        caster.cast(np.zeros((2, 3)), np.ones((2, 3)), 10.0, times=np.zeros(3))
    with pytest.raises(RaycastError, match="backend"):
        make_caster("optix", model, data, labels)
    groups = TimeGroups.from_times(np.array([0.2, 0.1, 0.2]), 3)
    assert groups.times.tolist() == [0.1, 0.2] and groups.index.tolist() == [1, 0, 1]


def test_missing_optional_backend_says_how_to_install(monkeypatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_open3d(name, *args, **kwargs):
        if name == "open3d":
            raise ImportError("No module named 'open3d'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_open3d)
    model, data, labels = _primitives()
    with pytest.raises(RaycastError, match="pip install open3d-cpu"):
        make_caster("open3d", model, data, labels)


def test_open3d_backend_without_open3d_is_a_config_error(monkeypatch) -> None:
    import importlib.util

    from sim.config import LidarConfig

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "open3d" else real(name, *a))
    with pytest.raises(ValueError, match=r"backend.*pip install open3d-cpu"):
        LidarConfig(backend="open3d")
    assert LidarConfig(backend="embree").backend == "embree"
