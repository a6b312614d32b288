"""World builder: route geometry, terrain, labels per object type and phase, determinism."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scenario_factories import tiny_scenario_dict

from sim.config import RouteConfig, ScenarioError, parse_scenario
from sim.geometry.route import Route, RouteError
from sim.world.build import VEHICLE_INSTANCE, build_world
from sim.world.pedestrian import PedestrianPath
from sim.world.stepping import Simulation
from sim.world.types import CLASS_ID, CLASS_NAMES, REFLECTIVITY, RETROREFLECTIVE


# --------------------------------------------------------------------------- route
def test_straight_route_point_and_heading() -> None:
    r = Route.from_config(RouteConfig(waypoints=[(0.0, 0.0), (10.0, 0.0)], spacing_m=0.5))
    assert r.length == pytest.approx(10.0)
    assert len(r.xy) == 21 and np.allclose(np.diff(r.s), 0.5)
    assert np.allclose(r.point_at(4.0, 1.5), [4.0, 1.5])  # q is to the left
    assert np.allclose(r.point_at(np.array([1.0, 2.0]), -1.0), [[1.0, -1.0], [2.0, -1.0]])
    assert r.heading_at(3.0) == pytest.approx(0.0)


def test_rounded_corner_length_is_hand_computed() -> None:
    # 90 deg corner with radius 2: two straights of 10 - 2 m and a quarter circle of 2 m radius
    r = Route(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), 0.1, 2.0)
    assert r.length == pytest.approx(16.0 + math.pi, abs=0.01)
    assert r.heading_at(r.length) == pytest.approx(math.pi / 2, abs=0.05)
    assert np.allclose(r.point_at(r.length), [10.0, 10.0])
    # the arc is centred at (8, 2); its midpoint lies at -45 deg: (8 + r/sqrt2, 2 - r/sqrt2)
    mid = r.point_at(8.0 + math.pi / 2)
    assert np.allclose(mid, [8.0 + math.sqrt(2), 2.0 - math.sqrt(2)], atol=0.01)


def test_route_rejects_s_beyond_end() -> None:
    r = Route(np.array([[0.0, 0.0], [5.0, 0.0]]))
    with pytest.raises(RouteError, match="outside"):
        r.point_at(6.0)


# --------------------------------------------------------------------------- pedestrians
def test_pedestrian_pose_hand_checked() -> None:
    p = PedestrianPath.from_relative((0.0, 0.0), [(4.0, 0.0), (4.0, 3.0)], 1.0, 2.0, "stop")
    T = p.pose_at(np.array([0.0, 4.0, 8.0, 20.0]))
    assert np.allclose(T[:, :2, 3], [[0, 0], [2, 0], [4, 2], [4, 3]])
    assert np.allclose(T[1, :3, 0], [1, 0, 0]) and np.allclose(T[2, :3, 0], [0, 1, 0])
    pp = PedestrianPath.from_relative((0.0, 0.0), [(4.0, 0.0), (4.0, 3.0)], 1.0, 2.0,
                                      "pingpong")
    T = pp.pose_at(np.array([2.0 + 9.0]))[0]  # walked 9 of 7 m: 2 m back from the end
    assert np.allclose(T[:2, 3], [4.0, 1.0]) and np.allclose(T[:3, 0], [0, -1, 0])
    lp = PedestrianPath.from_relative((1.0, 1.0), [(4.0, 0.0), (4.0, 3.0)], 1.0, 0.0, "loop")
    assert lp.length == pytest.approx(12.0)  # 4 + 3 + 5 back to the start
    assert np.allclose(lp.pose_at(np.array([13.0]))[0, :2, 3], [2.0, 1.0])


@pytest.mark.parametrize("loop", ["stop", "pingpong", "loop"])
def test_pedestrian_single_time_path_matches_array_path(loop: str) -> None:
    p = PedestrianPath.from_relative((1.0, 2.0), [(3.0, 0.0), (3.0, 4.0)], 1.2, 0.5, loop,
                                     height_fn=lambda x, y: 0.1 * x)
    ts = np.linspace(0.0, 20.0, 161)
    single = np.concatenate([p.pose_at(np.array([t])) for t in ts])
    np.testing.assert_allclose(single, p.pose_at(ts), atol=1e-12)
    # hand-checked: 1.2 m/s from t=0.5 s, at t=2 s the walker is 1.8 m along +x, z = 0.1 x
    np.testing.assert_allclose(p.pose_at(np.array([2.0]))[0, :3, 3], [2.8, 2.0, 0.28])


def test_pedestrian_mocap_follows_pose_at() -> None:
    d = tiny_scenario_dict()
    d["changes"] = [{"type": "pedestrian", "position": [0.0, -3.0], "waypoints": [[0.0, 6.0]],
                     "speed_mps": 1.5, "start_time_s": 0.2}]
    w = build_world(parse_scenario(d), "repeat")
    (m,) = w.info.movers
    assert np.all(w.info.labels.moving[m.geom_ids]) and np.all(w.info.labels.changed[m.geom_ids])
    sim = Simulation(w)
    sim.step(600)  # mocap set from pose_at(t) before each step; xpos lags one step
    T = m.pose_at(np.array([sim.time - sim.dt]))[0]
    assert np.allclose(w.data.xpos[m.body_id], T[:3, 3])
    assert T[1, 3] == pytest.approx(-3.0 + 1.5 * (sim.time - sim.dt - 0.2), abs=1e-9)


# --------------------------------------------------------------------------- labels
ALL_TYPES = {
    "name": "all",
    "seed": 1,
    "world": {
        "extent_m": [60.0, 40.0],
        "objects": [{"type": t, "position": [x, 8.0]} for t, x in
                    [("cone", -20), ("mannequin", -15), ("sign", -10), ("box", -5), ("pole", 0),
                     ("rock", 5), ("tree", 10), ("barrel", 15)]],
        "walls": [{"start": [-20.0, -10.0], "end": [-10.0, -10.0]}],
        "buildings": [{"center": [10.0, -12.0], "size_m": [6.0, 4.0, 3.0]}],
    },
    "route": {"waypoints": [[-25.0, 0.0], [25.0, 0.0]]},
    "changes": [{"type": t, "position": [x, -5.0]} for t, x in
                [("cone", -20), ("mannequin", -15), ("sign", -10), ("box", -5), ("barrel", 0)]]
    + [{"type": "pedestrian", "position": [5.0, -5.0], "waypoints": [[0.0, 1.0]]}],
}


def _ray_down(w, xy: tuple[float, float]) -> int:
    gid = np.array([-1], np.int32)
    mujoco.mj_ray(w.model, w.data, np.array([xy[0], xy[1], 30.0]), np.array([0.0, 0.0, -1.0]),
                  None, 1, -1, gid)
    return int(gid[0])


@pytest.mark.parametrize("phase", ["teach", "repeat"])
def test_every_object_is_labelled_with_its_instance_and_class(phase: str) -> None:
    w = build_world(parse_scenario(ALL_TYPES), phase)
    lab = w.info.labels
    expected = 10 + (6 if phase == "repeat" else 0)
    assert len(w.info.instances) == expected
    for inst in w.info.instances:
        g = np.flatnonzero(lab.instance == inst.id)
        assert len(g) >= 1
        assert np.all(lab.cls[g] == CLASS_ID[inst.cls]), inst
        assert np.all(lab.changed[g] == inst.changed)
        # a ray dropped on the object hits one of its own geoms, and the label says so
        hit = _ray_down(w, inst.xy)
        assert lab.instance[hit] == inst.id, (inst, CLASS_NAMES[lab.cls[hit]])
    changed_cls = {i.cls for i in w.info.instances if i.changed}
    assert changed_cls == (set() if phase == "teach" else
                           {"cone", "mannequin", "sign", "box", "barrel", "pedestrian"})
    ground = w.terrain_geom_id
    assert lab.cls[ground] == CLASS_ID["ground"] and lab.instance[ground] == 0
    assert _ray_down(w, (22.0, 15.0)) == ground


def test_reflectivity_and_visibility_labels() -> None:
    w = build_world(parse_scenario(ALL_TYPES), "repeat")
    lab, m = w.info.labels, w.model
    name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    cones = [i.id for i in w.info.instances if i.cls == "cone"]
    for iid in cones:  # stripe retroreflective, the rest plain cone
        g = np.flatnonzero(lab.instance == iid)
        assert sorted(lab.reflectivity[g]) == [REFLECTIVITY["cone"]] * 3 + [RETROREFLECTIVE]
    for iid in (i.id for i in w.info.instances if i.cls == "sign"):
        assert RETROREFLECTIVE in lab.reflectivity[lab.instance == iid]
    trees = lab.cls == CLASS_ID["tree"]
    assert np.allclose(lab.reflectivity[trees], REFLECTIVITY["tree"])  # vegetation low
    veh = w.vehicle.geom_ids
    assert np.all(lab.instance[veh] == VEHICLE_INSTANCE)
    assert np.all(lab.cls[veh] == CLASS_ID["vehicle"])
    visible = {name(g) for g in veh if lab.lidar_visible[g]}
    assert visible and all(n.startswith("strut") for n in visible)
    assert not lab.lidar_visible[[g for g in veh if name(g) == "chassis"][0]]
    assert lab.moving.sum() == 6 and np.all(lab.changed[lab.moving])


def test_teach_and_repeat_share_the_static_scene() -> None:
    sc = parse_scenario(ALL_TYPES)
    t, r = build_world(sc, "teach"), build_world(sc, "repeat")
    n = t.model.ngeom
    assert r.model.ngeom > n
    for f in ("geom_pos", "geom_size", "geom_quat", "geom_type"):
        assert np.array_equal(getattr(t.model, f), getattr(r.model, f)[:n]), f
    for f in ("instance", "cls", "changed", "reflectivity", "lidar_visible"):
        assert np.array_equal(getattr(t.info.labels, f), getattr(r.info.labels, f)[:n]), f
    assert np.all(r.info.labels.changed[n:]) and not np.any(t.info.labels.changed)


# --------------------------------------------------------------------------- terrain, scatter
FOREST = {
    "name": "f",
    "seed": 5,
    "world": {"extent_m": [40.0, 30.0],
              "terrain": {"kind": "rolling", "amplitude_m": 0.4, "wavelength_m": 15.0},
              "forest": {"density_per_100m2": 3.0, "keep_out_m": 3.5},
              "rocks": {"count": 6, "keep_out_m": 3.0}},
    "route": {"waypoints": [[-15.0, -5.0], [0.0, 0.0], [15.0, 5.0]]},
    "changes": [{"type": "cone", "along": [10.0, 0.0]}],
}


def test_heightfield_matches_terrain_height() -> None:
    d = dict(FOREST, world={**FOREST["world"], "forest": {}, "rocks": {}})
    w = build_world(parse_scenario(d), "teach")
    assert w.model.geom_type[w.terrain_geom_id] == mujoco.mjtGeom.mjGEOM_HFIELD
    rng = np.random.default_rng(0)
    xy = rng.uniform([-18, -13], [18, 13], size=(40, 2))
    z = []
    for x, y in xy:
        gid = np.array([-1], np.int32)
        dist = mujoco.mj_ray(w.model, w.data, np.array([x, y, 10.0]), np.array([0, 0, -1.0]),
                             None, 1, w.vehicle.body_id, gid)
        assert gid[0] == w.terrain_geom_id
        z.append(10.0 - dist)
    h = w.terrain_height(xy[:, 0], xy[:, 1])
    assert np.abs(h).max() > 0.1 and np.abs(h).max() <= 0.4 + 1e-9
    assert np.allclose(z, h, atol=0.01)


def test_scatter_keeps_out_of_the_corridor_and_never_places_changes() -> None:
    sc = parse_scenario(FOREST)
    w = build_world(sc, "repeat")
    trees = [i for i in w.info.instances if i.cls == "tree"]
    rocks = [i for i in w.info.instances if i.cls == "rock"]
    assert len(trees) > 5 and len(rocks) >= 1
    d_tree = w.route.distance_to(np.array([i.xy for i in trees]))
    assert d_tree.min() >= 3.5
    assert w.route.distance_to(np.array([i.xy for i in rocks])).min() >= 3.0
    assert [i.cls for i in w.info.instances if i.changed] == ["cone"]
    t = build_world(sc, "teach")
    assert [i.xy for i in t.info.instances] == [i.xy for i in w.info.instances if not i.changed]


def test_world_is_deterministic_given_the_seed() -> None:
    sc = parse_scenario(FOREST)
    a, b = build_world(sc, "repeat"), build_world(sc, "repeat")
    assert a.xml == b.xml
    assert np.array_equal(a.model.geom_pos, b.model.geom_pos)
    assert np.array_equal(a.model.hfield_data, b.model.hfield_data)
    assert np.array_equal(a.info.labels.instance, b.info.labels.instance)
    c = build_world(sc.model_copy(update={"seed": 6}), "repeat")
    assert c.xml != a.xml


def test_vehicle_starts_on_the_route_heading_along_it() -> None:
    w = build_world(parse_scenario(FOREST), "teach")
    x, y, yaw = w.vehicle.pose2d()
    assert np.allclose([x, y], w.route.xy[0])
    assert yaw == pytest.approx(w.route.yaw[0], abs=1e-6)
    # on the terrain, lifted clear of its curvature under the footprint (a few cm)
    assert 0.0 <= w.vehicle.base_pose()[2, 3] - float(w.terrain_height(x, y)) <= 0.05


def test_placement_outside_the_world_is_a_scenario_error() -> None:
    d = tiny_scenario_dict()
    d["changes"] = [{"type": "cone", "along": [2.0, 40.0]}]
    with pytest.raises(ScenarioError, match=r"^t\.toml: changes\[0\]\.along: places it at"):
        parse_scenario(d, "t.toml")  # the loader's checks catch it first
    # the world builder keeps its own check for scenarios that skipped them
    with pytest.raises(ScenarioError, match=r"^t\.toml: changes\[0\]: position"):
        build_world(parse_scenario(d, checks=False), "repeat", path="t.toml")


def test_bad_phase() -> None:
    with pytest.raises(ValueError, match="phase"):
        build_world(parse_scenario(tiny_scenario_dict()), "replay")  # type: ignore[arg-type]
