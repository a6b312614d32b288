import json
import sys

import pytest

from sim.docs import DOCS_DIR, RECORDS_DIR
from sim.docs.__main__ import main, record_command
from sim.docs.render import RecordError, check_all, render_page, render_record
from sim.io.records import record

TARGETS = [
    {"benchmark": "planner", "figure": "replan_ms_median", "label": "planner replan, median",
     "measured": 3.5, "unit": "ms", "target": "<= 30.0 ms", "met": True},
    {"benchmark": "planner", "figure": "success_rate", "label": "planner success",
     "measured": 0.5, "unit": "", "target": ">= 0.98", "met": False},
    {"benchmark": "planner", "figure": "other", "label": "not reported",
     "measured": None, "unit": "ms", "target": "<= 1 ms", "met": None},
]


@pytest.fixture
def recs(tmp_path):
    d = tmp_path / "records"
    record("lasersam bench planner --json", {"replan_ms_median": 3.5, "n": 60,
                                             "targets": TARGETS},
           d / "bench.json", kind="bench", load_at_start=[0.5, 0.25, 0.125],
           git={"commit": "0123456789abcdef", "dirty": False})
    return d


def test_bench_targets_table(recs):
    body, provenance = render_record("bench", records_dir=recs).split("\n\n")
    assert body.splitlines() == [
        "| figure | measured | target | met |",
        "|---|---|---|---|",
        "| planner replan, median | 3.5 ms | <= 30.0 ms | met |",
        "| planner success | 0.5 | >= 0.98 | not met |",
        "| not reported | - | <= 1 ms | missing |",
    ]
    assert "`lasersam bench planner --json`" in provenance
    assert "0.50 / 0.25 / 0.12 at the start" in provenance
    assert "commit `0123456789`" in provenance


def test_figures_view_lists_every_number(recs):
    body = render_record("bench", "figures", records_dir=recs).split("\n\n")[0]
    assert body.splitlines()[2:] == ["| `replan_ms_median` | 3.5 |", "| `n` | 60 |"]


def test_eval_views(tmp_path):
    row = {"key": "k", "label": "L", "segmenter": "-", "frames": 2,
           "full": {"iou": 0.5, "precision": 1.0, "recall": 0.5},
           "corridor": {"iou": None, "precision": None, "recall": None},
           "runtime_ms": {"mean": 2.0, "std": 1.0, "n": 2}}
    data = {"rows": [row], "scenarios": {"s": {"frames": 2, "rows": [row]}}}
    record("lasersam eval s", data, tmp_path / "ev.json", kind="eval")
    per = render_record("ev", "scenarios", records_dir=tmp_path).split("\n\n")[0]
    assert per.splitlines()[2] == "| s | 2 | 50.0% / - |"
    table = render_record("ev", records_dir=tmp_path)
    assert "| L | - | 2 | 50.0% |" in table


def test_markers_expand_outside_code_only(recs):
    page = ("# t\n<!-- lasersam:record bench -->\n```markdown\n<!-- lasersam:record nope -->\n"
            "```\n")
    out = render_page(page, records_dir=recs)
    assert "| planner replan, median | 3.5 ms |" in out
    assert "<!-- lasersam:record nope -->" in out


@pytest.mark.parametrize("marker, reason", [
    ("<!-- lasersam:record missing -->", "no such record"),
    ("<!-- lasersam:record bench sideways -->", "views targets and figures"),
    ("<!-- lasersam:nonsense -->", "unknown marker"),
    ("<!-- lasersam:schema extra -->", "takes no arguments"),
])
def test_bad_markers_name_the_page(recs, marker, reason):
    with pytest.raises(RecordError, match=reason) as err:
        render_page(marker, where="p.md", records_dir=recs)
    assert str(err.value).startswith("p.md: ")


def test_not_a_record(tmp_path):
    (tmp_path / "bad.json").write_text(json.dumps({"data": 1}))
    with pytest.raises(RecordError, match="missing format, kind, command"):
        render_record("bad", records_dir=tmp_path)
    assert len(check_all(tmp_path, tmp_path)) == 1


def test_record_command_keeps_stdout_json(tmp_path):
    cmd = [sys.executable, "-c", "import json; print(json.dumps({'a': 1.5}))"]
    assert record_command("r1", cmd, kind="bench", records_dir=tmp_path) == 0
    rec = json.loads((tmp_path / "r1.json").read_text())
    assert rec["data"] == {"a": 1.5} and rec["wall_s"] >= 0


def test_failed_command_writes_no_record(tmp_path):
    cmd = [sys.executable, "-c", "raise SystemExit(3)"]
    assert record_command("r2", cmd, kind="bench", records_dir=tmp_path) == 3
    assert not (tmp_path / "r2.json").exists()


def test_cli_bad_input_is_one_line(capsys):
    assert main(["record", "bad/name", "--", "lasersam", "bench", "planner"]) == 2
    assert main(["record", "ok", "--", "echo", "hi"]) == 2  # no kind for a non-lasersam command
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all(line.startswith("error: ") for line in err)


def test_the_manual_renders():
    assert check_all(DOCS_DIR, RECORDS_DIR) == []


def test_kind_from_the_command():
    from sim.docs.__main__ import infer_kind

    assert infer_kind(["lasersam", "bench", "planner", "--json"]) == "bench"
    assert infer_kind(["lasersam", "eval", "flat_lot"]) == "eval"
    assert infer_kind(["lasersam", "eval", "flat_lot", "--vary", "pose_error=0,0.1"]) == \
        "sensitivity"
    assert infer_kind(["lasersam", "sweep", "flat_lot"]) == "sweep"
    assert infer_kind(["lasersam", "eval", "flat_lot", "--sequence"]) == "tracking"


def test_tracking_table(tmp_path):
    row = {"key": "lasersam_3d_temporal", "label": "temporal", "mota": 0.5, "motp": 0.1,
           "idf1": 0.9, "hota": None, "id_switches": 2, "flicker": 0.25, "iou": 0.8,
           "precision": 0.9, "recall": 0.85, "frames": 40}
    data = {"methods": [row], "scenarios": {"a": 40}, "settings": {"hota": "not computed"}}
    record("lasersam eval a --sequence", data, tmp_path / "t.json", kind="tracking")
    out = render_record("t", records_dir=tmp_path)
    assert "| temporal (`lasersam_3d_temporal`) | 0.500 | 0.100 | 0.900 | - | 2 | 0.250 | " \
        "0.800 | 0.900 | 0.850 | 40 |" in out
    assert "Frames per scenario: a 40; HOTA: not computed." in out


def test_sensitivity_summary_and_curves(tmp_path):
    def row(iou):
        return {"key": "3d_baseline", "label": "3D", "full": {"iou": iou, "precision": 1.0,
                                                             "recall": iou}}
    data = {"axes": {"pose_error": ["0", "0.1"]},
            "pooled": [{"axes": {"pose_error": "0"}, "frames": 2, "rows": [row(0.5)]},
                       {"axes": {"pose_error": "0.1"}, "frames": 2, "rows": [row(0.25)]}]}
    record("lasersam eval x --vary pose_error=0,0.1", data, tmp_path / "s.json",
           kind="sensitivity")
    summary = render_record("s", records_dir=tmp_path)
    assert "| 0 | 2 | 50.0 / 100.0 / 50.0 |" in summary
    assert "| 0.1 | 2 | 25.0 / 100.0 / 25.0 |" in summary
    curves = render_record("s", "curves", records_dir=tmp_path)
    assert curves.startswith("![IoU, precision and recall against pose_error]"
                             "(data:image/png;base64,iVBOR")
