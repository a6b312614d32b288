"""The top-down renderer: world-to-pixel mapping, footprints and colours, hand-computed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.viz.topdown import (
    BACKGROUND,
    CHANGE,
    ROBOT,
    STATIC_OBJECT,
    TEACH_PATH,
    TREE,
    TopDownRenderer,
    ViewBox,
    footprint_corners,
    static_footprints,
)


def test_viewbox_maps_world_to_pixels():
    view = ViewBox.around(np.array([[0.0, 0.0], [10.0, 0.0]]), size=101, margin_m=5.0)
    # window x in [-5, 15], y in [-10, 10]: 20 m over 100 px -> 5 px/m
    assert view.scale == pytest.approx(5.0)
    np.testing.assert_allclose(
        view.to_pixels(np.array([[-5.0, -10.0], [5.0, 0.0], [15.0, 10.0]])),
        [[0, 100], [50, 50], [100, 0]],
    )


def test_footprint_corners_yawed():
    c = footprint_corners((1.0, 1.0, math.pi / 2), 2.0, 1.0)
    np.testing.assert_allclose(
        sorted(map(tuple, np.round(c, 9))), sorted([(0.5, 2.0), (0.5, 0.0), (1.5, 0.0), (1.5, 2.0)])
    )


def test_renderer_draws_robot_path_and_objects_where_expected():
    box = footprint_corners((5.0, 4.0, 0.0), 2.0, 2.0)  # a 2 x 2 m building at (5, 4)
    r = TopDownRenderer(
        np.array([[0.0, 0.0], [10.0, 0.0]]),
        [box],
        [STATIC_OBJECT],
        np.array([[8.0, -4.0, 1.0]]),
        [TREE],
        corridor_half_width_m=2.5,
        size=101,
    )
    img = r.draw((2.0, 0.0, 0.0), (1.5, 1.4), text="")
    assert img.shape == (101, 101, 3) and img.dtype == np.uint8

    def at(x, y):
        u, v = r.view.to_pixels(np.array([[x, y]]))[0].round().astype(int)
        return tuple(img[v, u])

    assert at(2.0, 0.0) == ROBOT
    assert at(8.0, 0.0) == TEACH_PATH
    assert at(5.0, 4.0) == STATIC_OBJECT and at(8.0, -4.0) == TREE
    assert at(5.0, 6.0) == BACKGROUND  # 1 m beyond the box edge (5 px at 5 px/m)
    assert img is not r.draw((2.0, 0.0, 0.0), (1.5, 1.4))  # fresh arrays


def test_static_footprints_from_a_mujoco_model():
    import mujoco

    from sim.world.types import CLASS_ID, GeomLabels

    xml = """<mujoco><worldbody>
      <geom type="plane" size="10 10 0.1"/>
      <geom type="box" pos="3 0 1" size="1 0.5 1" euler="0 0 90"/>
      <geom type="cylinder" pos="0 4 1" size="0.3 1"/>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    labels = GeomLabels.empty(model.ngeom)
    labels.cls[:] = [CLASS_ID["ground"], CLASS_ID["building"], CLASS_ID["tree"]]
    labels.changed[2] = True
    polys, pc, discs, dc = static_footprints(model, data, labels)
    assert len(polys) == 1 and pc == [STATIC_OBJECT]
    # rotated by 90 deg: the 1 m half-length now lies along y, the 0.5 m one along x
    lo, hi = polys[0].min(axis=0), polys[0].max(axis=0)
    np.testing.assert_allclose([lo, hi], [[2.5, -1.0], [3.5, 1.0]], atol=1e-5)
    np.testing.assert_allclose(discs, [[0.0, 4.0, 0.3]])
    assert dc == [CHANGE]  # a changed geom is drawn as a change whatever its class


def test_renderer_rejects_mismatched_objects():
    with pytest.raises(ValueError, match="one colour per shape"):
        TopDownRenderer(
            np.array([[0.0, 0.0], [1.0, 0.0]]), [np.zeros((4, 2))], [], np.zeros((0, 3)), [], 2.5
        )
