"""Vehicle physics: hand-computed drives on real MuJoCo contact, accessors, contacts."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scenario_factories import tiny_scenario_dict

from sim.config import parse_scenario
from sim.world.build import build_world
from sim.world.stepping import Simulation, SimulationError


def _sim(changes: list | None = None, **world) -> Simulation:
    d = tiny_scenario_dict()
    d["world"] = {**d["world"], **world}
    d["route"] = {"waypoints": [[-10.0, 0.0], [10.0, 0.0]]}
    if changes is not None:
        d["changes"] = changes
    w = build_world(parse_scenario(d), "repeat" if changes else "teach")
    sim = Simulation(w)
    sim.advance_to(0.3)  # settle on the suspension
    return sim


def test_straight_drive_covers_v_times_t() -> None:
    sim = _sim()
    veh = sim.world.vehicle
    x0, y0, _ = veh.pose2d()
    veh.set_command(1.0, 0.0)
    sim.advance_to(sim.time + 1.0)  # accelerate
    x1, _, _ = veh.pose2d()
    sim.advance_to(sim.time + 5.0)
    x2, y2, yaw2 = veh.pose2d()
    assert x2 - x1 == pytest.approx(1.0 * 5.0, rel=0.02)  # steady state: v t
    assert x2 - x0 == pytest.approx(1.0 * 6.0, rel=0.05)  # from rest, including the spin-up
    assert abs(y2 - y0) < 0.02 and abs(yaw2) < 0.01
    v, omega = veh.velocity()
    assert v == pytest.approx(1.0, abs=0.03) and abs(omega) < 0.01
    # wheel rate = v / r on all four wheels
    assert np.allclose(veh.wheel_speeds(), 1.0 / veh.cfg.wheel_radius_m, rtol=0.05)


@pytest.mark.parametrize("omega", [0.5, -0.5])
def test_turning_in_place_changes_yaw(omega: float) -> None:
    sim = _sim()
    veh = sim.world.vehicle
    x0, y0, yaw0 = veh.pose2d()
    veh.set_command(0.0, omega)
    sim.advance_to(sim.time + 4.0)
    x, y, yaw = veh.pose2d()
    dyaw = yaw - yaw0
    # skid steer realises only part of the commanded rate (wheel scrub) but turns the right way
    assert np.sign(dyaw) == np.sign(omega) and 0.15 * 2.0 < abs(dyaw) <= abs(omega) * 4.0
    assert np.hypot(x - x0, y - y0) < 0.2


def test_vehicle_rests_on_rolling_terrain() -> None:
    sim = _sim(terrain={"kind": "rolling", "amplitude_m": 0.4, "wavelength_m": 15.0},
               objects=[])
    sim.advance_to(1.5)
    veh = sim.world.vehicle
    T = veh.base_pose()
    z_ground = float(sim.world.terrain_height(T[0, 3], T[1, 3]))
    assert T[2, 3] == pytest.approx(z_ground, abs=0.04)
    assert np.allclose(veh.sensor_pose()[:3, 3], T[:3, 3] + T[:3, 2] * 0.843)
    assert abs(veh.velocity()[0]) < 0.05  # at rest, not sliding down
    assert sim.is_finite()


def test_drive_into_a_box_gives_contacts_with_it() -> None:
    sim = _sim(changes=[{"type": "box", "position": [-7.5, 0.0]}])
    w = sim.world
    box = next(i for i in w.info.instances if i.cls == "box")
    box_geoms = set(np.flatnonzero(w.info.labels.instance == box.id).tolist())
    assert w.vehicle.contact_geoms() == set()  # standing on the ground only
    w.vehicle.set_command(1.0, 0.0)
    seen: set[int] = set()
    for _ in range(40):
        sim.step(50)
        seen |= w.vehicle.contact_geoms()
    assert seen and seen <= box_geoms
    assert w.terrain_geom_id not in seen
    # the static box stops the vehicle: the chassis front (x + 0.76) stays behind its far face
    assert w.vehicle.pose2d()[0] + 0.76 < -7.5 + 0.3


def test_same_commands_same_trajectory() -> None:
    out = []
    for _ in range(2):
        sim = _sim()
        sim.world.vehicle.set_command(0.8, 0.3)
        sim.advance_to(2.0)
        out.append(sim.data.qpos.copy())
    assert np.array_equal(out[0], out[1])


def test_bad_command_and_time() -> None:
    sim = _sim()
    with pytest.raises(ValueError, match="finite"):
        sim.world.vehicle.set_command(float("nan"), 0.0)
    with pytest.raises(SimulationError, match="back in time"):
        sim.advance_to(0.0)


def test_footprint_and_mount() -> None:
    veh = _sim().world.vehicle
    assert veh.footprint == (1.52, 1.38)
    assert veh.T_vehicle_sensor[2, 3] == pytest.approx(0.843)
    assert veh.body_id > 0 and len(veh.geom_ids) >= 7


def test_set_pose_puts_the_vehicle_at_rest_at_the_pose() -> None:
    sim = _sim()
    veh = sim.world.vehicle
    veh.set_command(1.0, 0.0)
    sim.advance_to(sim.time + 0.5)  # moving
    yaw = np.deg2rad(30.0)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0, 0, 1]]
    T[:3, 3] = (3.0, -2.0, 0.4)
    veh.set_pose(T)
    mujoco.mj_forward(sim.model, sim.data)
    assert veh.pose2d() == pytest.approx((3.0, -2.0, yaw), abs=1e-9)
    np.testing.assert_allclose(veh.base_pose(), T, atol=1e-9)
    assert veh.velocity() == pytest.approx((0.0, 0.0), abs=1e-12)
    # the LiDAR site sits lidar_mount_z_m above the vehicle origin
    mount_z = sim.world.scenario.vehicle.lidar_mount_z_m
    assert veh.sensor_pose()[2, 3] == pytest.approx(0.4 + mount_z)
