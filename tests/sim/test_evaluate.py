"""Open-loop Table I evaluation: frames, tallies, table writers, and an end-to-end tiny run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lasersam.config import LaserSAMConfig
from sim.evaluate import (
    TABLE_METHODS,
    EvaluationError,
    MethodTally,
    frame_arc_lengths,
    poses_along,
    sam_methods,
)
from sim.table import PAPER_TABLE_I, format_markdown, paper_figures, write_tables


def _pose(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


# --------------------------------------------------------------------------- frames
def test_frame_arc_lengths_are_bin_midpoints() -> None:
    assert frame_arc_lengths(10.0, 4) == pytest.approx([1.25, 3.75, 6.25, 8.75])
    with pytest.raises(EvaluationError):
        frame_arc_lengths(10.0, 0)


def test_poses_along_interpolates_between_vertices() -> None:
    # vertices at x = 0, 1, 2 heading +x, then a vertex at (2, 1) heading +y (90 deg)
    V = np.stack([_pose(0, 0, 0), _pose(1, 0, 0), _pose(2, 0, 0), _pose(2, 1, np.pi / 2)])
    P = poses_along(V, np.array([0.5, 2.5, -1.0, 99.0]))
    assert P[0][:3, 3] == pytest.approx([0.5, 0.0, 0.0])
    assert P[1][:3, 3] == pytest.approx([2.0, 0.5, 0.0])
    # halfway between yaw 0 and 90 deg: slerp gives 45 deg
    assert np.arctan2(P[1][1, 0], P[1][0, 0]) == pytest.approx(np.pi / 4)
    assert P[2][:3, 3] == pytest.approx([0.0, 0.0, 0.0])  # clipped to the start
    assert P[3][:3, 3] == pytest.approx([2.0, 1.0, 0.0])  # clipped to the end
    for T in P:
        assert T[:3, :3] @ T[:3, :3].T == pytest.approx(np.eye(3))


def test_poses_along_skips_repeated_vertices_and_rejects_static() -> None:
    V = np.stack([_pose(0, 0, 0), _pose(0, 0, 0), _pose(4, 0, 0)])
    assert poses_along(V, np.array([1.0]))[0][:3, 3] == pytest.approx([1.0, 0, 0])
    with pytest.raises(EvaluationError, match="do not move"):
        poses_along(np.stack([_pose(1, 1, 0)] * 3), np.array([0.0]))
    with pytest.raises(EvaluationError):
        poses_along(np.eye(4)[None], np.array([0.0]))


# --------------------------------------------------------------------------- methods, tallies
def test_method_specs_cover_table_one() -> None:
    assert [m.key for m in TABLE_METHODS] == [
        "pixel_baseline",
        "lasersam_pixel",
        "3d_baseline",
        "lasersam_3d",
    ]
    base = LaserSAMConfig(iou_threshold=0.75)
    cfg = TABLE_METHODS[1].config(base)
    assert (cfg.method, cfg.prompts, cfg.segmenter, cfg.iou_threshold) == (
        "lasersam",
        "pixel",
        "geometric",
        0.75,
    )
    sam_pix, sam_3d = sam_methods("sam_vit_b")
    cfg = sam_3d.config(base, "/tmp/ckpt.pth")
    assert (cfg.segmenter, cfg.checkpoint, cfg.prompts) == ("sam_vit_b", "/tmp/ckpt.pth", "3d")
    assert sam_pix.prompts == "pixel"
    assert base.method == "lasersam" and base.prompts == "3d"  # the base is not modified


def test_tally_pools_counts_then_ratios() -> None:
    t = MethodTally()
    t.add("full", {"tp": 3, "fp": 1, "fn": 0})
    t.add("full", {"tp": 1, "fp": 0, "fn": 5})  # IoU 3/4 and 1/6 per frame; pooled 4/10
    t.add("corridor", {"tp": 0, "fp": 0, "fn": 0})
    t.runtimes_ms += [10.0, 14.0]
    row = t.row(TABLE_METHODS[3], "geometric")
    assert row["full"]["iou"] == pytest.approx(4 / 10)
    assert row["full"]["precision"] == pytest.approx(4 / 5)
    assert row["full"]["recall"] == pytest.approx(4 / 9)
    assert row["corridor"]["iou"] is None and row["corridor"]["precision"] is None
    assert row["runtime_ms"]["mean"] == pytest.approx(12.0)
    assert row["runtime_ms"]["std"] == pytest.approx(np.sqrt(8.0))  # sample std of 10, 14
    other = MethodTally()
    other.add("full", {"tp": 6, "fp": 0, "fn": 0})
    t.merge(other)
    assert t.counts["full"] == [10, 1, 5]
    assert TABLE_METHODS[0] and t.row(TABLE_METHODS[0], "geometric")["segmenter"] == "-"


# --------------------------------------------------------------------------- table writers
def test_paper_table_one_figures() -> None:
    # hand-copied from paper/lasersam.tex, Table I
    assert PAPER_TABLE_I["lasersam_3d"].full == (0.733, 0.865, 0.828)
    assert PAPER_TABLE_I["lasersam_3d"].corridor == (0.804, 0.944, 0.845)
    assert PAPER_TABLE_I["3d_baseline"].runtime_ms == (80.6, 13.2)
    assert PAPER_TABLE_I["pixel_baseline"].full[0] == 0.137
    assert paper_figures("lasersam_sam_3d")["full"]["iou"] == 0.733
    assert paper_figures("something_else") is None


def _fake_result() -> dict:
    t = MethodTally()
    t.add("full", {"tp": 3, "fp": 1, "fn": 0})
    t.add("corridor", {"tp": 3, "fp": 0, "fn": 0})
    t.runtimes_ms += [5.0, 7.0]
    rows = [t.row(m, "geometric") for m in TABLE_METHODS]
    return {
        "rows": rows,
        "scenarios": {"demo": {"frames": 2, "rows": rows}},
        "frames": 2,
        "settings": {"frames_per_scenario": 2},
        "notes": ["a note"],
    }


def test_write_tables(tmp_path: Path) -> None:
    md, js = write_tables(_fake_result(), tmp_path)
    text = md.read_text()
    assert "| LaserSAM with 3D Difference Prompts | geometric | 2 | 75.0% (73.3%) |" in text
    assert "6.0 ± 1.4 (356.2 ± 30.9)" in text
    assert "## demo (2 frames)" in text and "a note" in text
    data = json.loads(js.read_text())
    assert [r["key"] for r in data["rows"]] == [m.key for m in TABLE_METHODS]
    assert data["rows"][2]["paper"]["full"]["precision"] == 0.955
    assert data["rows"][0]["corridor"]["iou"] == 1.0
    assert format_markdown(_fake_result()).count("| Pixel Difference Baseline |") == 2
