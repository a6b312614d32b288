"""bench scale: the seeded routes by hand, the report's figures on fake numbers, the CLI."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.bench import scale, suite
from sim.bench.scale_routes import (
    CHANGE_EVERY_M,
    change_arcs,
    polyline_length,
    route_waypoints,
    scale_scenario,
)
from sim.bench.targets import target_rows
from sim.cli import main
from sim.config import parse_scenario
from sim.geometry.route import Route


@pytest.mark.parametrize("length", [30.0, 100.0, 1000.0])
def test_route_is_as_long_as_asked(length: float) -> None:
    xy = route_waypoints(length, seed=3)
    assert polyline_length(xy) == pytest.approx(length, abs=1e-6)
    assert np.all(np.diff(xy[:, 0]) > 0)  # it meanders forward, never back over itself
    smooth = Route(xy, 0.25, 6.0).length  # the smoothed route cuts the corners a little
    assert 0.97 * length <= smooth <= length


def test_changes_every_25_m() -> None:
    assert change_arcs(100.0) == [12.5, 37.5, 62.5, 87.5]
    assert change_arcs(30.0) == [12.5]  # the next, at 37.5 m, is past the end
    arcs = change_arcs(1000.0)
    assert len(arcs) == 40 and set(np.diff(arcs)) == {CHANGE_EVERY_M} and arcs[-1] <= 992.0


@pytest.mark.parametrize("kind", ["forest", "lot"])
def test_scenarios_check_and_repeat_their_seed(kind: str) -> None:
    a, b = scale_scenario(kind, 100.0, 5), scale_scenario(kind, 100.0, 5)
    assert a == b and a["route"] != scale_scenario(kind, 100.0, 6)["route"]
    sc = parse_scenario(a, "<test>")  # every check passes
    assert [c.along[0] for c in sc.changes] == change_arcs(100.0)
    ex, ey = sc.world.extent_m
    xy = np.asarray(a["route"]["waypoints"])
    assert np.all(np.abs(xy[:, 0]) <= ex / 2 - 19.9) and np.all(np.abs(xy[:, 1]) <= ey / 2 - 19.9)


def test_a_10_km_route_folds_into_rows_and_checks() -> None:
    xy = route_waypoints(10_000.0, seed=0)
    assert polyline_length(xy) == pytest.approx(10_000.0, abs=1e-6)
    assert np.ptp(xy[:, 0]) == pytest.approx(1000.0) and np.ptp(xy[:, 1]) < 480.0  # 10 rows
    for kind in ("forest", "lot"):  # within every budget (a world of ~1040 x 505 m)
        sc = parse_scenario(scale_scenario(kind, 10_000.0), "<test>")
        assert len(sc.changes) == len(change_arcs(Route.from_config(sc.route).length))


def _fake_rows() -> list[dict[str, Any]]:
    def row(kind: str, length: float, peak: float, wall_s: float, dist: float,
            record_bytes: int, route_m: float) -> dict[str, Any]:
        taught = {"teach_wall_s": 1.0, "route_m": route_m, "vertices": 1,
                  "record_bytes": record_bytes, "teach_reached_goal": True}
        rep = {"wall_s": wall_s, "sim_time_s": 2 * wall_s, "realtime_factor": 2.0,
               "distance_m": dist, "reached_goal": True, "end_reason": "goal", "changes": 4,
               "changes_avoided": 4, "collisions": 0, "peak_rss_mb": peak}
        return scale.summarise_row(kind, length, 4, taught, rep)

    return [row("forest", 100, 500.0, 4.0, 100.0, 9_000_000, 99.0),
            row("forest", 1000, 600.0, 46.0, 1000.0, 88_000_000, 990.0),
            row("lot", 100, 400.0, 3.0, 100.0, 4_000_000, 99.0),
            row("lot", 1000, 560.0, 36.0, 1000.0, 40_000_000, 990.0)]


def test_rows_and_figures_by_hand() -> None:
    rows = _fake_rows()
    assert rows[0]["wall_ms_per_m"] == 40.0 and rows[1]["wall_ms_per_m"] == 46.0
    assert rows[1]["record_mb_per_km"] == round(88.0 / 0.99, 1) == 88.9
    out = scale.summarise(rows)
    # forest: 600/500 = 1.2, 46/40 = 1.15; lot: 560/400 = 1.4, 36/30 = 1.2 -> the worse kind
    assert out["peak_rss_ratio"] == 1.4 and out["wall_per_m_ratio"] == 1.2
    assert out["record_mb_per_km_max"] == 90.9  # forest 100 m: 9 MB over 0.099 km
    assert out["peak_rss_mb_max"] == 600.0 and out["realtime_factor_min"] == 2.0
    met = {r["figure"]: r["met"] for r in target_rows({"scale": out})}
    assert met == {"peak_rss_ratio": False, "wall_per_m_ratio": True,
                   "record_mb_per_km_max": True, "peak_rss_mb_max": None,
                   "realtime_factor_min": None}
    one = scale.summarise([rows[0]])  # one length: no ratios
    assert one["peak_rss_ratio"] is None and one["wall_per_m_ratio"] is None


def test_run_benchmark_with_a_fake_runner() -> None:
    seen, lines = [], []

    def runner(job, scenario, cache):  # noqa: ANN001, ANN202 - a fake of in_fresh_process
        seen.append((job.__name__, scenario["name"]))
        if job is scale.teach_job:
            return {"teach_wall_s": 1.0, "route_m": 29.5, "vertices": 30,
                    "record_bytes": 2_000_000, "teach_reached_goal": True}
        return {"wall_s": 15.0, "sim_time_s": 30.0, "realtime_factor": 2.0, "distance_m": 30.0,
                "reached_goal": True, "end_reason": "goal", "changes": 1,
                "changes_avoided": 1, "collisions": 0, "peak_rss_mb": 450.0}

    out = scale.run_benchmark(lengths_m=[60, 30], kinds=["lot"], runner=runner,
                              progress=lines.append)
    assert [r["length_m"] for r in out["runs"]] == [30.0, 60.0]  # sorted
    assert seen == [("teach_job", "scale_lot_30m"), ("repeat_job", "scale_lot_30m"),
                    ("teach_job", "scale_lot_60m"), ("repeat_job", "scale_lot_60m")]
    assert out["runs"][0]["wall_ms_per_m"] == 500.0 and out["peak_rss_ratio"] == 1.0
    assert len(lines) == 4 and "500.0 ms/m" in lines[1]
    assert "scale" not in suite.BENCHMARKS  # not part of bench all


def test_a_real_30_m_lot_route_in_fresh_processes() -> None:
    out = scale.run_benchmark(lengths_m=[30], kinds=["lot"], record_quantum_m=0.02)
    (row,) = out["runs"]
    assert row["route_m"] == pytest.approx(30.0, rel=0.03) and row["vertices"] >= 25
    assert row["distance_m"] > 20 and row["wall_ms_per_m"] > 0 and row["realtime_factor"] > 0
    assert 100 < row["peak_rss_mb"] < 4096 and 0 < row["record_mb_per_km"] < 100
    assert row["changes"] == 1 and out["record_mb_per_km_max"] == row["record_mb_per_km"]


@pytest.mark.parametrize(("argv", "message"), [
    (["--km", "0"], "--km '0': lengths must be positive numbers"),
    (["--lengths-m", "100,x"], "--lengths-m '100,x': expected comma-separated numbers"),
    (["--lengths-m", "5"], "route length 5 m is outside [20, 20000] m"),
    (["--kinds", "desert"], "--kinds 'desert': each must be one of forest, lot"),
    (["--repeats", "3"], "--repeats does not apply to scale"),
    (["--km", "30"], "route length 30000 m is outside [20, 20000] m"),
])
def test_bad_arguments_exit_2(argv: list[str], message: str,
                              capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "scale", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_scale_flags_belong_to_scale(capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "lidar", "--km", "1"]) == 2
    assert "--km applies to the scale target only" in capsys.readouterr().err
