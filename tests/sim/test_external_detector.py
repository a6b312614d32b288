"""A detector from outside the project, found by its entry point, in eval, run, sweep and the env.

The example package (``tests/plugins/example_detector``, a voxel-difference detector) is
installed into a temporary folder (``pip install --no-deps --target``) that is put on
``sys.path`` and ``PYTHONPATH`` (for the sweep's worker processes) for this module only, so
nothing stays installed.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scenario_factories import boxes_scenario_dict, write_scenario
from scipy.spatial import cKDTree

from lasersam.metrics import pointwise_metrics

PLUGIN_SRC = Path(__file__).resolve().parents[1] / "plugins" / "example_detector"



@pytest.fixture(scope="module")
def plugin(tmp_path_factory: pytest.TempPathFactory):
    """The example package installed into a temporary folder on sys.path and PYTHONPATH."""
    d = tmp_path_factory.mktemp("plugin")
    src = d / "src"
    shutil.copytree(PLUGIN_SRC, src)  # pip builds in the source folder: keep tests/ clean
    site = d / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                    "--no-index", "--quiet", "--target", str(site), str(src)],
                   check=True, capture_output=True)
    old_env = os.environ.get("PYTHONPATH")
    sys.path.insert(0, str(site))
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), old_env) if p)
    importlib.invalidate_caches()
    yield site
    sys.path.remove(str(site))
    if old_env is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old_env
    sys.modules.pop("example_detector", None)
    importlib.invalidate_caches()


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(scenario file, teach cache folder), taught once."""
    from sim.config import load_scenario
    from sim.teach.cache import load_or_teach

    d = tmp_path_factory.mktemp("ext")
    path = d / "boxes.toml"
    write_scenario(path, boxes_scenario_dict("boxes"))
    load_or_teach(load_scenario(path), cache_dir=d / "cache", progress=False)
    return path, d / "cache"


def test_entry_point_is_found(plugin: Path) -> None:
    from lasersam.detectors import available, resolve_factory

    assert available()["voxel_diff"] == "example_detector:make_detector"
    assert resolve_factory("voxel_diff").__module__ == "example_detector"


def test_eval_row_matches_a_hand_check(plugin: Path, world: tuple[Path, Path]) -> None:
    """The row's counts are the frames' own, and every point obeys the voxel rule."""
    from sim.experiments.table1 import evaluate

    path, cache = world
    counted = {"tp": 0, "fp": 0, "fn": 0}
    checked = []

    def hook(ev, frame) -> None:
        scan, keep, dets = ev.last_frame
        det = dets["voxel_diff"]
        map_cloud = ev._map_cloud(frame.vertex)
        T_ws = ev.lidar.T_world_sensor_now()
        T_ms = np.linalg.inv(ev.teach.vertex_poses[frame.vertex]) @ T_ws
        xyz = scan.xyz[keep].astype(np.float64) @ T_ms[:3, :3].T + T_ms[:3, 3]
        dist = cKDTree(map_cloud.xyz).query(xyz)[0]
        # 0.3 m voxels: within 0.3 m of a map point -> a neighbour voxel is occupied; farther
        # than 2 voxel diagonals -> none of the 27 is
        assert not det.changed[dist < 0.3].any()
        far = det.in_view & (dist > 2 * 0.3 * np.sqrt(3))
        assert det.changed[far].all()
        pred = np.zeros(len(scan), bool)
        pred[keep] = det.changed
        in_view = np.zeros(len(scan), bool)
        in_view[keep] = dets["pixel_baseline"].in_view
        m = pointwise_metrics(pred, np.asarray(scan.changed, bool), in_view)
        for k in counted:
            counted[k] += m[k]
        checked.append(int(far.sum()))

    result = evaluate([path], frames_per_scenario=2, cache_dir=cache, progress=False,
                      detectors=["voxel_diff"], frame_hook=hook)
    row = next(r for r in result["rows"] if r["key"] == "voxel_diff")
    assert row["method"] == "voxel_diff" and row["frames"] == 2
    assert {k: row["full"][k] for k in counted} == counted
    # the new box, 3 m+ from any map point but standing on the ground: its points more than
    # two voxel diagonals above the ground are found
    assert counted["tp"] > 0 and row["full"]["recall"] > 0.3, row["full"]
    assert sum(checked) > 0
    assert [r["key"] for r in result["rows"]][:5] == [
        "pixel_baseline", "lasersam_pixel", "3d_baseline", "lasersam_3d_paper", "lasersam_3d"]


def test_eval_cli_row_and_bad_methods(plugin: Path, world: tuple[Path, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main

    path, cache = world
    args = [str(path), "--frames-per-scenario", "1", "--cache-dir", str(cache), "--no-progress"]
    out = tmp_path / "out"
    assert main(["eval", *args, "--out", str(out), "--method", "voxel_diff[voxel_m=0.5]"]) == 0
    data = json.loads((out / "table.json").read_text())
    assert data["rows"][-1]["key"] == "voxel_diff_voxel_m_0.5"
    assert "--method voxel_diff[voxel_m=0.5]" in (out / "table.md").read_text()
    capsys.readouterr()
    for bad, says in (("nope", "no detector of that name"), ("nope_mod:make", "cannot import"),
                      ("voxel_diff[voxel_m=-1]", "the factory failed"),
                      ("voxel_diff[size=1]", "no option 'size'")):
        out = tmp_path / f"bad_{len(says)}"
        assert main(["eval", *args, "--out", str(out), "--method", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and bad in err and says in err, err
        assert not out.exists()  # failed before any work


@pytest.mark.slow
def test_run_drives_with_the_plugin(plugin: Path, world: tuple[Path, Path], tmp_path: Path
                                    ) -> None:
    from sim.cli import main

    path, cache = world
    out = tmp_path / "run"
    assert main(["run", str(path), "--method", "voxel_diff", "--out", str(out), "--cache-dir",
                 str(cache), "--quiet", "--no-panels"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["method"] == "voxel_diff"
    assert m["perception"]["frames"] > 0 and m["perception"]["tp"] > 0  # it saw the box
    assert m["collisions"] == 0


@pytest.mark.slow
def test_sweep_worker_resolves_the_plugin(plugin: Path, world: tuple[Path, Path],
                                          tmp_path: Path) -> None:
    from sim.experiments.sweep import run_sweep

    path, cache = world
    out = tmp_path / "sweep"
    res = run_sweep([path], [5], out, workers=1, cache_dir=cache, progress=False,
                    method="voxel_diff", jitter=False)
    assert not res.failed and len(res.ran) == 1
    record = json.loads((out / "episodes" / "boxes" / "seed_5.json").read_text())
    assert record["method"] == "voxel_diff" and record["worker_pid"] != os.getpid()
    assert record["metrics"]["method"] == "voxel_diff"
    assert record["metrics"]["perception"]["tp"] > 0


@pytest.mark.slow
def test_gym_env_takes_the_plugin(plugin: Path, world: tuple[Path, Path]) -> None:
    from sim.config import load_scenario
    from sim.envs.errors import EnvConfigError
    from sim.envs.repeat import RepeatEnv

    path, cache = world
    sc = load_scenario(path)
    with pytest.raises(EnvConfigError, match="no detector of that name"):
        RepeatEnv(sc, cache_dir=cache, method="nope")
    env = RepeatEnv(sc, cache_dir=cache, method="voxel_diff")
    try:
        env.reset(seed=5)
        methods = set()
        for _ in range(12):
            env.step(np.array([0.5, 0.0], np.float32))
            frame = env._session.last_frame
            if frame is not None:
                methods.add(frame.detection.method)
        assert methods == {"voxel_diff"}
        assert type(env._session.detector).__name__ == "VoxelDiffDetector"
    finally:
        env.close()


class _FailsWarmUp:
    def warm_up(self) -> None:
        raise RuntimeError("no keyframes for me")

    def detect(self, *args, **kwargs):  # pragma: no cover (never reached)
        raise AssertionError


def failing_warm_up(context):
    return _FailsWarmUp()


def test_run_reports_a_failing_warm_up(world: tuple[Path, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A warm_up that fails for the teach ends the episode before its first frame (exit 1)."""
    from sim.cli import main

    path, cache = world
    spec = f"{__name__}:failing_warm_up"
    out = tmp_path / "r"
    rc = main(["run", str(path), "--method", spec, "--out", str(out), "--cache-dir",
               str(cache), "--quiet", "--no-panels"])
    err = [line for line in capsys.readouterr().err.splitlines() if spec in line]
    assert rc == 1 and len(err) == 1, err
    assert "warm_up failed (RuntimeError: no keyframes for me)" in err[0]
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] and m["end_reason"] == "detector_error" and m["frames"] == 0
    assert m["detector_error"]["method"] == spec and m["detector_error"]["frame"] is None
