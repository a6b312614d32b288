"""The vehicle's start on a slope (sim.world.build.start_pose) and the repeat's settling."""

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from sim.world.build import start_pose


class _Plane:
    """z = a x + b y (vectorised, as Terrain.height)."""

    def __init__(self, a: float, b: float) -> None:
        self.a, self.b = a, b

    def height(self, x, y):
        return self.a * np.asarray(x, float) + self.b * np.asarray(y, float)


def _route(x: float, y: float, yaw: float) -> SimpleNamespace:
    return SimpleNamespace(xy=np.array([[x, y]]), yaw=np.array([yaw]))


def test_level_ground_keeps_the_level_heading():
    pos, quat = start_pose(_route(1.0, 2.0, 0.3), _Plane(0.0, 0.0), 1.52, 1.38)
    np.testing.assert_allclose(pos, [1.0, 2.0, 0.01])
    assert quat is None


def test_a_side_slope_stands_the_vehicle_on_its_plane():
    # z = 0.3 x, heading +y: the slope is across the vehicle (roll atan 0.3 = 16.7 deg)
    pos, quat = start_pose(_route(2.0, 0.0, np.pi / 2), _Plane(0.3, 0.0), 1.52, 1.38)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.array(quat))
    R = R.reshape(3, 3)
    n = np.array([-0.3, 0.0, 1.0]) / np.sqrt(1.09)
    np.testing.assert_allclose(R[:, 2], n, atol=1e-9)  # up: the terrain normal
    np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-9)  # forward: the route
    assert np.degrees(np.arccos(R[2, 2])) == pytest.approx(np.degrees(np.arctan(0.3)))
    # over the route's point, 1 cm from the plane along its normal (a plane: no lift)
    np.testing.assert_allclose(pos, [2.0, 0.0, 0.6 + 0.01 / n[2]], atol=1e-9)


def test_a_hollow_lifts_the_vehicle_clear_of_its_rims():
    class Bowl:
        def height(self, x, y):
            return 0.2 * (np.asarray(x, float) ** 2 + np.asarray(y, float) ** 2)

    pos, quat = start_pose(_route(0.0, 0.0, 0.0), Bowl(), 1.52, 1.38)
    # level at the bottom (zero gradient), lifted by the rim under its corners (0.76, 0.69)
    assert quat is None and pos[2] == pytest.approx(0.01 + 0.2 * (0.76 ** 2 + 0.69 ** 2))
    pos, quat = start_pose(_route(0.5, 0.0, 0.0), Bowl(), 1.52, 1.38)
    # on the bowl's side the corners rise above the tangent plane: lifted clear of them
    assert quat is not None and pos[2] > 0.2 * 0.25 + 0.01 + 0.05
