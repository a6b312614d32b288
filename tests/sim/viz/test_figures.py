import matplotlib.image as mpimg
import numpy as np
import pytest

from sim.viz.figures import ChangeMarker, plot_frame_panel, plot_trajectory


def test_trajectory_png_is_written(tmp_path):
    s = np.linspace(0, 20, 50)
    teach = np.c_[s, np.zeros_like(s)]
    repeat = np.c_[s, 0.8 * np.exp(-((s - 10) ** 2) / 4)]
    out = plot_trajectory(
        tmp_path / "trajectory.png",
        teach_xy=teach,
        repeat_xy=repeat,
        changes=[ChangeMarker((10.0, -0.5), 0.3, "cone", True)],
        detected_xy=np.array([[10.0, -0.5], [10.1, -0.4]]),
        corridor_half_width_m=2.5,
    )
    img = mpimg.imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert not list(tmp_path.glob(".*tmp*"))  # atomic write leaves no temp file


def test_frame_panel_png_is_written(tmp_path):
    h, w = 128, 256
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[60:, :] = 120
    masks = np.zeros((1, 2, h, w), bool)
    masks[0, 1, 40:70, 100:120] = True
    truth = masks[0, 1].copy()
    det = np.zeros((h, w), bool)
    det[45:70, 100:125] = True
    out = plot_frame_panel(tmp_path / "f.png", map_rgb=rgb, live_rgb=rgb,
                           prompts_uv=np.array([[110, 55]]), masks=masks,
                           mask_changed=np.array([True]), truth_image=truth, detected_image=det)
    assert mpimg.imread(out).shape[2] in (3, 4)


def test_bad_shapes_raise(tmp_path):
    with pytest.raises(ValueError, match="teach_xy"):
        plot_trajectory(tmp_path / "t.png", teach_xy=np.zeros((1, 2)), repeat_xy=np.zeros((0, 2)),
                        changes=[], detected_xy=np.zeros((0, 2)))
    with pytest.raises(ValueError, match="map_rgb"):
        plot_frame_panel(tmp_path / "f.png", map_rgb=np.zeros((4, 4)), live_rgb=np.zeros((4, 4)),
                         prompts_uv=np.zeros((0, 2)), masks=np.zeros((0, 2, 4, 4)),
                         mask_changed=np.zeros(0), truth_image=np.zeros((4, 4)),
                         detected_image=np.zeros((4, 4)))


def test_frame_panel_without_ground_truth_marks_detections_red(tmp_path):
    h, w = 128, 256
    rgb = np.zeros((h, w, 3), np.uint8)
    det = np.zeros((h, w), bool)
    det[40:90, 80:180] = True

    def reddish(path):
        img = mpimg.imread(path)[..., :3]
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        return int(np.count_nonzero((r > 0.8) & (g < 0.2) & (b < 0.2)))

    kw = dict(map_rgb=rgb, live_rgb=rgb, prompts_uv=np.zeros((0, 2)),
              masks=np.zeros((0, 2, h, w)), mask_changed=np.zeros(0), detected_image=det)
    no_truth = reddish(plot_frame_panel(tmp_path / "a.png", truth_image=None, **kw))
    all_true = reddish(plot_frame_panel(tmp_path / "b.png", truth_image=det, **kw))
    assert no_truth > 1000 and all_true < no_truth / 10  # with truth they are TPs (green)
