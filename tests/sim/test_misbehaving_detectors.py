"""Misbehaving detectors (tests/plugins/bad_detectors.py) through run, eval, sweep and the env.

Each failure is the detector's alone and is reported in one line naming the method, the frame
and the field: ``run`` ends the episode with ``detector_error`` (files whole, exit 1), ``eval``
marks the row failed and computes the others (exit 1, also with ``--vary``), ``sweep`` records
the episode failed and runs the others (exit 1), the env raises ``DetectorError``. A detector
that sleeps is stopped by ``--detector-timeout-s``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from scenario_factories import boxes_scenario_dict, write_scenario, write_tiny_scenario

PLUGINS = str(Path(__file__).resolve().parents[1] / "plugins")


@pytest.fixture(scope="module", autouse=True)
def bad_detectors_importable():
    """tests/plugins on sys.path and on PYTHONPATH (the sweep's worker processes)."""
    old = os.environ.get("PYTHONPATH")
    sys.path.insert(0, PLUGINS)
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (PLUGINS, old) if p)
    yield
    sys.path.remove(PLUGINS)
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("bad")
    return write_tiny_scenario(d / "tiny.toml"), d / "cache"


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("bad_eval")
    return write_scenario(d / "boxes.toml", boxes_scenario_dict("boxes")), d / "cache"


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if "--method bad_detectors" in line]


@pytest.mark.parametrize(("spec", "says", "at_frame"), [
    ("bad_detectors:long_changed[at=1]", r"changed has (\d+) entries, the live cloud (\d+)", True),
    ("bad_detectors:raises[at=1]", "detect raised RuntimeError: boom on call 1", True),
    ("bad_detectors:factory_fails", "the factory failed (ValueError: cannot use", False),
    ("bad_detectors:warm_up_fails", "warm_up failed (RuntimeError: no map for me)", False),
])
def test_run_ends_with_detector_error(spec: str, says: str, at_frame: bool,
                                      tiny: tuple[Path, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    import re

    from sim.cli import main

    path, cache = tiny
    out = tmp_path / "run"
    rc = main(["run", str(path), "--method", spec, "--out", str(out), "--cache-dir", str(cache),
               "--quiet", "--no-panels"])
    lines = _error_lines(capsys.readouterr().err)
    assert rc == 1 and len(lines) == 1, lines
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["end_reason"] == "detector_error" and m["method"] == spec
    err = m["detector_error"]
    assert err["method"] == spec and err["reason"] in lines[0]
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert len(frames) == m["frames"]
    if not at_frame:  # before the first frame: no step ran
        assert m["frames"] == 0 and err["frame"] is None and says in err["message"]
        return
    found = re.search(says, err["message"])
    assert found, err
    if "long_changed" in spec:  # three entries too many, against the cloud handed in
        assert int(found[1]) == int(found[2]) + 3
    # the second perception frame failed, and it is the last line, numbered as the error
    assert m["perception"]["frames"] == 1 and frames[-1]["frame"] == err["frame"]
    assert frames[-1]["end_reason"] == "detector_error"
    assert [f["end_reason"] for f in frames[:-1]] == [None] * (len(frames) - 1)


BAD_ROWS = {
    "bad_detectors:long_changed[at=1]": "boxes frame 1: changed has",
    "bad_detectors:int_changed": "boxes frame 0: changed has dtype int64, expected bool",
    "bad_detectors:nan_changed": "boxes frame 0: changed holds",
    "bad_detectors:raises[at=1]": "boxes frame 1: detect raised RuntimeError: boom on call 1",
    "bad_detectors:factory_fails": "boxes: the factory failed (ValueError: cannot use",
    "bad_detectors:warm_up_fails": "boxes: warm_up failed (RuntimeError: no map for me)",
    "bad_detectors:sleeps[at=1,sleep_s=20]": "boxes frame 1: detect did not return within 1 s",
}


def test_eval_marks_failed_rows_and_computes_the_others(
        boxes: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from lasersam.detectors import method_key
    from sim.cli import main

    path, cache = boxes
    out = tmp_path / "eval"
    methods = [a for spec in [*BAD_ROWS, "bad_detectors:quiet"] for a in ("--method", spec)]
    rc = main(["eval", str(path), "--frames-per-scenario", "2", "--cache-dir", str(cache),
               "--no-progress", "--out", str(out), "--detector-timeout-s", "1", *methods])
    err = capsys.readouterr().err
    assert rc == 1
    data = json.loads((out / "table.json").read_text())
    rows = {r["key"]: r for r in data["rows"]}
    for spec, says in BAD_ROWS.items():
        row = rows[method_key(spec)]
        assert row["failed"] is not None and says in row["failed"]["reason"], row["failed"]
        assert row["failed"]["method"] == spec
        assert sum(row["failed"]["reason"] in line for line in err.splitlines()) == 1
    assert len(data["failed"]) == len(BAD_ROWS)
    quiet = method_key("bad_detectors:quiet")
    for key in ("pixel_baseline", "lasersam_3d", quiet):  # computed, whole
        assert rows[key]["failed"] is None and rows[key]["frames"] == 2
    assert rows["lasersam_3d"]["full"]["tp"] > 0  # the new box is found
    assert rows[quiet]["full"]["tp"] == 0  # it says nothing changed
    md = (out / "table.md").read_text()
    assert md.count("**(failed)**") == 2 * len(BAD_ROWS)  # pooled and per scenario
    assert "## Failed rows" in md and all(says in md for says in BAD_ROWS.values())


def test_eval_vary_records_the_failed_method(boxes: tuple[Path, Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from lasersam.detectors import method_key
    from sim.cli import main

    path, cache = boxes
    out = tmp_path / "vary"
    key = method_key("bad_detectors:raises[at=1]")
    rc = main(["eval", str(path), "--frames-per-scenario", "2", "--cache-dir", str(cache),
               "--no-progress", "--out", str(out), "--vary", "intensity_noise=0",
               "--method", "bad_detectors:raises[at=1]"])
    err = capsys.readouterr().err
    assert rc == 1 and "boom on call 1" in err
    data = json.loads((out / "sensitivity.json").read_text())
    (record,) = data["records"]
    failed = {m["key"]: m["failed"] for m in record["methods"]}
    assert "boxes frame 1: detect raised RuntimeError" in failed[key]["reason"]
    assert all(v is None for k, v in failed.items() if k != key)
    rows = {r["key"]: r for r in data["pooled"][0]["rows"]}
    assert rows[key]["failed"] and rows["lasersam_3d"]["failed"] is None
    assert "| failed |" in (out / "summary.md").read_text()


def test_sweep_records_a_stuck_episode_failed_and_runs_the_others(
        tiny: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main
    from sim.experiments.sweep import EpisodeJob, load_result

    path, cache = tiny
    out = tmp_path / "sweep"
    spec = "bad_detectors:sleeps[seed=1,at=1,sleep_s=20]"  # seed 1's second frame hangs
    rc = main(["sweep", str(path), "--seeds", "0:2", "--method", spec, "--out", str(out),
               "--cache-dir", str(cache), "--no-progress", "--detector-timeout-s", "1"])
    err = capsys.readouterr().err
    assert rc == 1 and "frame" in err and "did not return within 1 s" in err
    ok = json.loads((out / "episodes" / "tiny" / "seed_0.json").read_text())
    assert "failed" not in ok and ok["metrics"]["end_reason"] != "detector_error"
    bad = json.loads((out / "episodes" / "tiny" / "seed_1.json").read_text())
    assert bad["failed"]["kind"] == "detector_error" and spec in bad["failed"]["reason"]
    assert bad["metrics"]["detector_error"]["kind"] == "timeout"
    agg = json.loads((out / "aggregate.json").read_text())
    assert agg["scenarios"]["tiny"]["failed"] == 1 and agg["scenarios"]["tiny"]["episodes"] == 1
    assert agg["overall"]["failed"] == 1 and agg["missing"] == []
    assert agg["failures"]["tiny"]["seeds"] == [1]
    assert load_result(EpisodeJob("tiny", 1, str(path), bad["scenario_digest"]), out) is None


def test_env_raises_detector_error_naming_the_method(tiny: tuple[Path, Path]) -> None:
    import gymnasium as gym

    from lasersam.detectors import DetectorError
    from sim.config import load_scenario
    from sim.envs.repeat import RepeatEnv

    path, cache = tiny
    sc = load_scenario(path)
    spec = "bad_detectors:nan_changed[at=1]"
    env = RepeatEnv(sc, cache_dir=cache, method=spec)
    try:
        env.reset(seed=2)
        with pytest.raises(DetectorError) as info:
            for _ in range(50):
                env.step(np.array([0.5, 0.0], np.float32))
        assert info.value.method == spec and info.value.frame is not None
        assert "changed holds" in info.value.message
        with pytest.raises(gym.error.ResetNeeded):
            env.step(np.array([0.5, 0.0], np.float32))
    finally:
        env.close()
    env = RepeatEnv(sc, cache_dir=cache, method="bad_detectors:warm_up_fails")
    try:
        with pytest.raises(DetectorError, match="warm_up failed"):
            env.reset(seed=2)
    finally:
        env.close()


def test_run_with_the_perception_worker_ends_the_same_way(tiny: tuple[Path, Path],
                                                          tmp_path: Path) -> None:
    """On the worker thread the failure surfaces when its frame is released, named the same."""
    from sim.cli import main

    path, cache = tiny
    out = tmp_path / "run"
    spec = "bad_detectors:raises[at=1]"
    assert main(["run", str(path), "--method", spec, "--out", str(out), "--cache-dir",
                 str(cache), "--quiet", "--no-panels", "--perception-worker"]) == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["end_reason"] == "detector_error" and "boom on call 1" in m["detector_error"]["reason"]
    frames = (out / "frames.jsonl").read_text().splitlines()
    assert 1 <= m["detector_error"]["frame"] <= len(frames) == m["frames"]
