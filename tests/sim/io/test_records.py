import json
import subprocess

import pytest

from sim.io import records


def test_cpu_model_and_flags_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: sse avx2 fma avx2\n"
                    "processor\t: 1\nmodel name\t: other\nflags\t\t: nothing\n")
    assert records.cpu_model_and_flags(info) == ("Test CPU 9000", ["avx2", "fma", "sse"])


def test_record_stamps_and_writes(tmp_path):
    path = records.record("lasersam bench planner --json", {"replan_ms_median": 3.5},
                          tmp_path / "sub" / "r.json", kind="bench", load_at_start=[1.0, 2.0, 3.0],
                          wall_s=12.3456)
    rec = json.loads(path.read_text())
    assert rec["format"] == "lasersam-record/1"
    assert rec["kind"] == "bench"
    assert rec["command"] == "lasersam bench planner --json"
    assert rec["data"] == {"replan_ms_median": 3.5}
    assert rec["wall_s"] == 12.346
    assert rec["load_average"]["start"] == [1.0, 2.0, 3.0]
    assert len(rec["load_average"]["end"]) == 3
    assert rec["date"].endswith("Z") and len(rec["date"]) == 20
    assert set(rec["machine"]) == {"hostname", "system", "arch", "python", "cpu_model",
                                   "cpu_count", "cpu_flags"}
    head = subprocess.run(["git", "-C", str(records.ROOT), "rev-parse", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    assert rec["git"]["commit"] == head
    assert isinstance(rec["git"]["dirty"], bool)
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]  # no temporary file left


def test_git_state_outside_a_checkout(tmp_path):
    assert records.git_state(tmp_path) == {"commit": None, "dirty": None}


def test_git_given_is_kept(tmp_path):
    git = {"commit": "a" * 40, "dirty": True}
    rec = json.loads(records.record("x", 1, tmp_path / "r.json", kind="run", git=git).read_text())
    assert rec["git"] == git


def test_a_record_needs_its_command(tmp_path):
    with pytest.raises(ValueError, match="command"):
        records.record("  ", {}, tmp_path / "r.json", kind="bench")
