"""``lasersam bench all --json-out``: written after each benchmark, kept when a run stops."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sim.bench import suite
from sim.cli import main as cli_main

FIGURES: dict[str, dict[str, Any]] = {
    "lidar": {"lidar_scan_ms": 7.5, "scan_speedup_vs_mujoco": 60.0, "agreement": 0.999},
    "perception": {"total_ms": 19.0},
    "planner": {"replan_ms_median": 3.5, "replan_ms_p90": 9.9, "success_rate": 1.0},
}


def fake_runners(monkeypatch: pytest.MonkeyPatch, fail: dict[str, BaseException],
                 seen: list[dict[str, Any]], json_out: Path) -> None:
    """Each benchmark returns its FIGURES (or {}); those in ``fail`` raise instead.

    Each call first reads ``json_out`` as it is then (None before the first write).
    """

    def fake_runner(name: str) -> suite.Runner:
        def run(**_: Any) -> dict[str, Any]:
            seen.append(json.loads(json_out.read_text()) if json_out.exists() else None)
            if name in fail:
                raise fail[name]
            return dict(FIGURES.get(name, {}))

        return run

    monkeypatch.setattr(suite, "runner", fake_runner)


def test_a_run_stopped_in_its_second_benchmark_keeps_the_first(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bench.json"
    seen: list[dict[str, Any]] = []
    fake_runners(monkeypatch, {"perception": KeyboardInterrupt()}, seen, out)
    assert cli_main(["bench", "all", "--json-out", str(out)]) == 130  # Ctrl-C
    assert seen[0] is None  # nothing written before the first benchmark ran ...
    assert seen[1]["results"] == {"lidar": FIGURES["lidar"]}  # ... lidar's, before perception
    data = json.loads(out.read_text())
    assert data["complete"] is False and data["results"] == {"lidar": FIGURES["lidar"]}
    assert data["stopped_in"] == "perception" and list(data["wall_s"]) == ["lidar"]
    assert [(r["figure"], r["met"]) for r in data["targets"]] == [
        ("lidar_scan_ms", True), ("scan_speedup_vs_mujoco", True), ("agreement", True)]
    assert [p.name for p in tmp_path.iterdir()] == ["bench.json"]  # no temporary file left
    assert capsys.readouterr().err.splitlines()[-1] == "interrupted"


def test_a_benchmark_that_raises_is_recorded_and_the_others_run(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sub" / "bench.json"  # its folder is made
    seen: list[dict[str, Any]] = []
    fake_runners(monkeypatch, {"planner": RuntimeError("no OMPL\n  at all")}, seen, out)
    assert cli_main(["bench", "all", "--json-out", str(out)]) == 1
    assert len(seen) == len(suite.BENCHMARKS)  # every benchmark ran
    assert seen[3]["errors"] == {"planner": "RuntimeError: no OMPL at all"}  # written at once
    data = json.loads(out.read_text())
    assert data["complete"] is True and list(data["wall_s"]) == list(suite.BENCHMARKS)
    assert "planner" not in data["results"] and len(data["results"]) == len(suite.BENCHMARKS) - 1
    planner_rows = [r for r in data["targets"] if r["benchmark"] == "planner"]
    # its six targets (single objects: median, p90, success; dense fields: the same three)
    assert len(planner_rows) == 6 and all(r["measured"] is None for r in planner_rows)
    captured = capsys.readouterr()
    assert captured.err.splitlines()[-1] == "bench planner failed: RuntimeError: no OMPL at all"
    assert any(ln.split()[:2] == ["planner", "60"] and ln.endswith("(failed)")
               for ln in captured.out.splitlines())
    assert any(ln.startswith("planner replan, median ") and ln.endswith(" missing")
               for ln in captured.out.splitlines())  # its figures


def test_json_out_is_checked_before_any_work(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seen: list[dict[str, Any]] = []
    fake_runners(monkeypatch, {}, seen, tmp_path / "unused.json")
    assert cli_main(["bench", "all", "--json-out", str(tmp_path)]) == 2
    assert f"--json-out {tmp_path}: is a folder, not a file" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert cli_main(["bench", "all", "--json-out", str(tmp_path / "file" / "b.json")]) == 2
    assert "--json-out" in capsys.readouterr().err
    assert cli_main(["bench", "lidar", "--json-out", str(tmp_path / "b.json")]) == 2
    assert "--json-out applies to all only" in capsys.readouterr().err
    assert seen == []


def test_all_passes_the_segmenter_to_perception_only_when_asked(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    calls: dict[str, dict[str, Any]] = {}

    def fake_runner(name: str) -> suite.Runner:
        def run(**kwargs: Any) -> dict[str, Any]:
            calls[name] = kwargs
            return {}

        return run

    monkeypatch.setattr(suite, "runner", fake_runner)
    assert cli_main(["bench", "all", "--json"]) == 0
    assert calls["perception"] == {"repeats": 5, "seed": 0}  # geometric: MobileSAM not asked
    assert calls["sweep"] == {"repeats": 4, "seed": 0}
    assert cli_main(["bench", "all", "--segmenter", "mobile_sam", "--no-levers", "--json"]) == 0
    assert calls["perception"] == {"repeats": 5, "seed": 0, "segmenter": "mobile_sam",
                                   "checkpoint": None, "levers": False}
