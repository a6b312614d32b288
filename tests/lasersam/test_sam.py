import os
from pathlib import Path

import numpy as np
import pytest
from sam_guard import import_torch_sam_or_skip

torch, _ = import_torch_sam_or_skip()

from lasersam import LaserSAM, LaserSAMConfig, SegmenterUnavailable, make_segmenter  # noqa: E402
from lasersam.segmenters.sam import (  # noqa: E402
    CHECKPOINT_ENV,
    SamSegmenter,
    build_tiny_sam,
)


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("sam") / "tiny_sam.pth"
    torch.save(build_tiny_sam(64).state_dict(), path)
    return path


def test_tiny_checkpoint_loads_and_predicts(tiny_ckpt):
    seg = make_segmenter("sam_tiny", checkpoint=str(tiny_ckpt), device="cpu")
    assert isinstance(seg, SamSegmenter) and seg.device == "cpu"
    img = np.random.default_rng(0).integers(0, 255, (128, 256, 3)).astype(np.uint8)
    seg.set_image(img)
    masks = seg.predict(np.array([[10, 20], [200, 100], [255, 127]]))
    assert masks.shape == (3, 128, 256) and masks.dtype == bool
    assert seg.predict(np.zeros((0, 2), np.int64)).shape == (0, 128, 256)


def test_prompt_coordinates_reach_sam_scaled_in_xy_order(tiny_ckpt):
    seg = SamSegmenter("sam_tiny", checkpoint=tiny_ckpt, device="cpu")
    seen = {}
    orig = seg.model.prompt_encoder.forward

    def spy(points=None, boxes=None, masks=None):
        seen["coords"], seen["labels"] = points[0].clone(), points[1].clone()
        return orig(points=points, boxes=boxes, masks=masks)

    seg.model.prompt_encoder.forward = spy
    seg.set_image(np.zeros((128, 256, 3), np.uint8))
    seg.predict(np.array([[100, 20], [8, 120]]))
    # longest side 256 -> 64: scale 0.25, x stays first
    assert seen["coords"].shape == (2, 1, 2)
    assert seen["coords"][:, 0].tolist() == [[25.0, 5.0], [2.0, 30.0]]
    assert seen["labels"].tolist() == [[1], [1]]


def test_checkpoint_from_environment(tiny_ckpt, monkeypatch):
    monkeypatch.setenv(CHECKPOINT_ENV, str(tiny_ckpt))
    seg = make_segmenter("sam_tiny", device="cpu")
    assert seg.model.image_encoder.img_size == 64


def test_missing_checkpoint_explains_the_fix(monkeypatch, tmp_path):
    monkeypatch.delenv(CHECKPOINT_ENV, raising=False)
    with pytest.raises(SegmenterUnavailable, match="sam_vit_b_01ec64.pth"):
        make_segmenter("sam_vit_b")
    with pytest.raises(SegmenterUnavailable, match="does not exist"):
        make_segmenter("sam_vit_b", checkpoint=str(tmp_path / "nope.pth"))


def test_not_a_checkpoint(tmp_path, tiny_ckpt):
    junk = tmp_path / "junk.pth"
    junk.write_bytes(os.urandom(256))
    with pytest.raises(SegmenterUnavailable, match="not a SAM checkpoint"):
        SamSegmenter("sam_tiny", checkpoint=junk, device="cpu")
    wrong = tmp_path / "wrong.pth"
    torch.save({"foo.weight": torch.zeros(3)}, wrong)
    with pytest.raises(SegmenterUnavailable, match="architecture"):
        SamSegmenter("sam_tiny", checkpoint=wrong, device="cpu")
    # a tiny checkpoint is not a ViT-B checkpoint (shapes/keys differ)
    with pytest.raises(SegmenterUnavailable, match="architecture"):
        SamSegmenter("sam_vit_b", checkpoint=tiny_ckpt, device="cpu")


def test_lasersam_runs_with_sam_backend(tiny_ckpt, forest, new_box):
    scene = forest.static.with_new(new_box)
    live = forest.live(scene, seed=3)
    cfg = LaserSAMConfig(segmenter="sam_tiny", checkpoint=str(tiny_ckpt), device="cpu")
    det = LaserSAM(cfg).detect(forest.map, live, forest.T_cam_map, forest.T_cam_live)
    assert len(det.prompts) >= 1
    assert det.live_masks.shape == (len(det.prompts), 128, 256)
    assert det.changed.shape == (len(live),)


def test_device_is_chosen_automatically():
    from lasersam.segmenters.sam import auto_device

    assert auto_device(None) == ("cuda" if torch.cuda.is_available() else "cpu")
    assert auto_device("cpu") == "cpu"
