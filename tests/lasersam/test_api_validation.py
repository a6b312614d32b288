"""The public API checks its arguments: LaserSAM's config and segmenter, PointCloud's arrays."""

from __future__ import annotations

import numpy as np
import pytest

from lasersam import LaserSAM
from lasersam.config import LaserSAMConfig
from lasersam.types import LaserSAMError, PointCloud


# ----------------------------------------------------------------- LaserSAM(config)
def test_config_forms_accepted() -> None:
    assert LaserSAM().config == LaserSAMConfig()
    assert LaserSAM(None).config == LaserSAMConfig()
    cfg = LaserSAMConfig(num_prompts=3)
    assert LaserSAM(cfg).config is cfg
    ls = LaserSAM({"segmenter": "geometric", "camera": {"width": 64, "height": 32}})
    assert ls.config == LaserSAMConfig(camera={"width": 64, "height": 32})
    assert (ls.camera.width, ls.camera.height) == (64, 32)


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"segmentr": "geometric"}, "LaserSAM config: unknown key 'segmentr'"),
        ({"camera": {"widht": 64}}, "LaserSAM config: unknown key 'camera.widht'"),
        ({"camera": {"width": 2}},
         "LaserSAM config: camera.width: Input should be greater than or equal to 8 (got 2)"),
        ({"num_prompts": 0, "iou_threshold": 2.0},
         "LaserSAM config: num_prompts: Input should be greater than or equal to 1 (got 0) "
         "(and 1 more)"),
    ],
)
def test_bad_mapping_is_one_line_value_error_naming_the_key(mapping: dict, message: str) -> None:
    with pytest.raises(ValueError) as info:
        LaserSAM(mapping)
    assert isinstance(info.value, LaserSAMError)
    assert str(info.value) == message


def test_unknown_segmenter_in_mapping_names_it() -> None:
    with pytest.raises(LaserSAMError, match=r"^LaserSAM config: segmenter: unknown segmenter "
                                            r"'nope'; known: .*geometric"):
        LaserSAM({"segmenter": "nope"})


@pytest.mark.parametrize("bad", ["geometric", 5, ["segmenter"], LaserSAMConfig])
def test_other_config_types_are_type_errors(bad: object) -> None:
    with pytest.raises(TypeError, match="LaserSAM config must be a LaserSAMConfig, a mapping or "
                                        f"None, got {type(bad).__name__}$"):
        LaserSAM(bad)  # type: ignore[arg-type]


def test_segmenter_must_be_a_segmenter() -> None:
    with pytest.raises(TypeError, match="segmenter must be a lasersam Segmenter or None, got str"):
        LaserSAM(segmenter="geometric")  # type: ignore[arg-type]


# ----------------------------------------------------------------- PointCloud
def test_valid_clouds_are_normalised() -> None:
    pc = PointCloud([[1, 2, 3], [4, 5, 6]], [1, 2], labels=np.array([7.0, 8.0]))
    assert pc.xyz.dtype == np.float64 and pc.intensity.dtype == np.float32
    assert pc.labels is not None and pc.labels.dtype == np.int64
    assert pc.labels.tolist() == [7, 8]
    assert PointCloud(np.zeros((2, 3)), labels=np.array([True, False])).labels.tolist() == [1, 0]
    empty = PointCloud(np.zeros((0, 3)))
    assert len(empty) == 0 and empty.intensity.shape == (0,)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"xyz": np.zeros((2, 4))}, "PointCloud.xyz must have shape (N, 3), got (2, 4)"),
        ({"xyz": np.zeros(3)}, "PointCloud.xyz must have shape (N, 3), got (3,)"),
        ({"xyz": None}, "PointCloud.xyz must have shape (N, 3), got ()"),
        ({"xyz": np.ones((2, 3), bool)},
         "PointCloud.xyz must be numeric (float or int), got dtype bool"),
        ({"xyz": np.zeros((2, 3), complex)},
         "PointCloud.xyz must be numeric (float or int), got dtype complex128"),
        ({"xyz": np.array([[0.0, np.nan, 0.0], [np.inf, 0.0, 0.0], [1.0, 1.0, 1.0]])},
         "PointCloud.xyz holds 2 NaN/inf entries; drop invalid returns first"),
        ({"xyz": np.zeros((2, 3)), "intensity": np.zeros(3)},
         "PointCloud.intensity has 3 entries but xyz has 2 points"),
        ({"xyz": np.zeros((1, 3)), "intensity": np.array([-1.0])},
         "PointCloud.intensity must be >= 0"),
        ({"xyz": np.zeros((1, 3)), "intensity": np.array([1e300])},
         "PointCloud.intensity holds values beyond the range of float32"),
        ({"xyz": np.zeros((2, 3)), "labels": np.array([1.0, np.nan])},
         "PointCloud.labels holds 1 NaN/inf entries; drop invalid returns first"),
        ({"xyz": np.zeros((2, 3)), "labels": np.array([1.5, 2.0])},
         "PointCloud.labels must be whole numbers within the int64 range"),
        ({"xyz": np.zeros((1, 3)), "labels": np.array([2**63 + 5], np.uint64)},
         "PointCloud.labels holds values beyond the int64 range"),
        ({"xyz": np.zeros((2, 3)), "labels": np.array(["a", "b"])},
         "PointCloud.labels must be integer (int, bool or whole floats), got dtype <U1"),
        ({"xyz": np.zeros((2, 3)), "labels": np.zeros(1, np.int64)},
         "PointCloud.labels has 1 entries but xyz has 2 points"),
    ],
)
def test_bad_clouds_name_the_field(kwargs: dict, message: str) -> None:
    with pytest.raises(LaserSAMError) as info:
        PointCloud(**kwargs)
    assert str(info.value) == message


def test_ragged_input_is_a_laser_sam_error() -> None:
    with pytest.raises(LaserSAMError, match=r"^PointCloud.xyz must be an array of shape \(N, 3\)"):
        PointCloud([[1.0, 2.0, 3.0], [1.0, 2.0]])  # type: ignore[arg-type]
