from __future__ import annotations

import numpy as np
import pytest

from sim.experiments.table1.sequence import SequenceScore, flicker, tracking_markdown


def test_flicker_hand_computed() -> None:
    # frames 0-3; objects a, b. Pairs (visible in k and k+1, found in k):
    # 0->1: a (found in 1), b (missed in 1); 1->2: a (missed in 2); b not found in 1: no pair;
    # 2->3: b visible only in 2: no pair; a not found in 2: no pair. 1 of 3 ... 2 of 3 missed
    visible = [{"a", "b"}, {"a", "b"}, {"a", "b"}, {"a"}]
    found = [{"a", "b"}, {"a"}, set(), {"a"}]
    assert flicker(visible, found) == pytest.approx(2 / 3)
    # frames 1 and 2 not consecutive (a gap): only the 0->1 pairs count: b missed of a, b
    assert flicker(visible, found, [True, False, True]) == pytest.approx(1 / 2)
    assert flicker([{"a"}], [{"a"}]) is None


def test_sequence_score_ids_switches_and_flicker() -> None:
    # one object (points 0-9) over 4 frames; frame 2 misses it. Method A keeps one id; method
    # B has a new id every frame: 2 switches (frames 1 and 3 follow a match with another id)
    obj = np.arange(10)
    a, b = SequenceScore(), SequenceScore()
    for k in range(4):
        hyp = {} if k == 2 else {"t1": obj}
        a.add("s", k, {7: obj}, hyp)
        b.add("s", k, {7: obj}, {} if k == 2 else {f"f{k}": obj})
    sa, sb = a.summary(), b.summary()
    # MOTA = 1 - (FN 1 + FP 0 + switches) / 4 GT
    assert sa["mota"] == pytest.approx(0.75) and sa["id_switches"] == 0
    assert sb["id_switches"] == 2 and sb["mota"] == pytest.approx(1 - 3 / 4)
    assert sa["motp"] == pytest.approx(0.0)  # perfect overlaps: distance 1 - IoU = 0
    # IDF1 = 2 IDTP / (GT + predictions): A 2*3 / (4 + 3); B 2*1 / 7
    assert sa["idf1"] == pytest.approx(6 / 7) and sb["idf1"] == pytest.approx(2 / 7)
    # flicker: pairs 0->1 (kept), 1->2 (missed): 1 of 2
    assert sa["flicker"] == pytest.approx(0.5)


def test_hota_is_trackeval_s_on_hand_computed_sequences() -> None:
    pytest.importorskip("trackeval")
    # the sequence above: 3 of 4 frames found with IoU 1, so at every threshold DetA =
    # TP / (TP + FN + FP) = 3/4; A keeps one id: AssA = 3 / (3 + 1 + 0) = 3/4 -> HOTA 3/4;
    # B's three ids match once each: AssA = 1 / (1 + 3 + 0) = 1/4 -> HOTA sqrt(3/16)
    obj = np.arange(10)
    a, b = SequenceScore(), SequenceScore()
    for k in range(4):
        a.add("s", k, {7: obj}, {} if k == 2 else {"t1": obj})
        b.add("s", k, {7: obj}, {} if k == 2 else {f"f{k}": obj})
    assert a.summary()["hota"] == pytest.approx(0.75)
    assert b.summary()["hota"] == pytest.approx(np.sqrt(3 / 16))


def test_hota_is_null_without_trackeval(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys
    monkeypatch.setitem(sys.modules, "trackeval", None)  # import fails
    monkeypatch.setitem(sys.modules, "trackeval.metrics", None)
    s = SequenceScore()
    s.add("s", 0, {1: np.arange(10)}, {"h": np.arange(10)})
    assert s.summary()["hota"] is None


def test_a_low_overlap_is_no_match() -> None:
    s = SequenceScore()
    s.add("s", 0, {1: np.arange(10)}, {"h": np.arange(6, 16)})  # IoU 4/16 < 0.5
    m = s.summary()
    assert m["mota"] == pytest.approx(1 - 2 / 1)  # 1 miss + 1 false positive over 1 object
    md = tracking_markdown({"methods": [{"key": "k", "label": "L", **m, "iou": None,
                                         "precision": 0.5, "recall": None, "frames": 1}]})
    assert "| L (`k`) |" in md and "| - |" in md


def test_eval_sequence_cli_end_to_end(tmp_path, capsys) -> None:
    import json

    from sim.cli import main
    from tests.scenario_factories import boxes_scenario_dict, write_scenario

    path = write_scenario(tmp_path / "boxes.toml",
                          boxes_scenario_dict("boxes", beams=64, columns=512))
    out = tmp_path / "out"
    rc = main(["eval", str(path), "--sequence", "--out", str(out), "--cache-dir",
               str(tmp_path / "cache"), "--no-progress"])
    assert rc == 0
    data = json.loads((out / "tracking.json").read_text())
    rows = {r["key"]: r for r in data["methods"]}
    assert list(rows) == ["lasersam_3d", "lasersam_3d_temporal"]
    keys = {"key", "label", "mota", "motp", "idf1", "hota", "id_switches", "flicker", "iou",
            "precision", "recall"}
    assert all(keys <= set(r) for r in rows.values())
    single, temporal = rows["lasersam_3d"], rows["lasersam_3d_temporal"]
    assert single["frames"] == temporal["frames"] == data["scenarios"]["boxes"] > 10
    # one static new box: the single-frame row has a new id every frame, the temporal one
    # keeps its track's
    assert temporal["idf1"] > 0.8 > single["idf1"]
    assert temporal["id_switches"] < single["id_switches"]
    assert temporal["iou"] >= single["iou"] - 1e-9
    assert "| LaserSAM-3D temporal" in (out / "tracking.md").read_text()
    assert main(["eval", str(path), "--sequence", "--method", "dufomap", "--out",
                 str(tmp_path / "o2")]) == 2
    assert "--sequence" in capsys.readouterr().err
