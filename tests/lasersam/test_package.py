import subprocess
import sys

from lasersam.bench import LIVE_POINTS, MAP_POINTS, run_benchmark


def test_import_is_light():
    code = (
        "import sys, lasersam; from lasersam import LaserSAM, PointCloud; "
        "bad = [m for m in ('torch', 'mujoco', 'ompl', 'sim') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bench_reports_all_stages():
    r = run_benchmark(repeats=1, seed=0)
    assert (r["live_points"], r["map_points"]) == (LIVE_POINTS, MAP_POINTS) == (131072, 300000)
    for k in ("self_check_ms", "render_ms", "prompts_ms", "segment_ms", "compare_ms", "total_ms"):
        assert r[k] > 0
    assert r["segmenter"] == "geometric" and r["repeats"] == 1
    assert r["instances"] == 3 and r["point_iou"] >= 0.9  # the 3 new objects are found
    assert r["self_check_applied"] and r["self_check_map_ms"] > 0  # its map target: once
    # without the visibility evidence 0.85 on the self-checked (true) pose, 0.88 on the given one
    assert r["total_ms_no_visibility"] > 0 and r["point_iou_no_visibility"] >= 0.8
    # the prompts stage in its parts: one detection's parts add up to its prompts stage
    # (each rounded to 0.1 ms)
    parts = [r[f"prompts_{k}_ms"] for k in ("visibility", "difference", "points")]
    assert parts[0] > 0 and abs(sum(parts) - r["prompts_ms"]) <= 0.2 + 1e-9
