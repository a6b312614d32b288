"""Worker processes: parallel teaching fills the cache; workers die with a SIGKILLed driver."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from scenario_factories import tiny_scenario_dict

from sim.config import load_scenario
from sim.experiments.sweep import make_jobs, run_sweep
from sim.teach.cache import cached_teach_dir, load_or_teach, teach_all


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, str)):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {v!r}")


def write_toml(d: dict[str, Any], path: Path) -> Path:
    """A scenario dict as TOML: top-level values first, then one table per section."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_write_toml_round_trips_the_tiny_scenario(tmp_path: Path) -> None:
    sc = load_scenario(write_toml(tiny_scenario_dict(), tmp_path / "tiny.toml"))
    assert sc.name == "tiny" and (sc.lidar.beams, sc.lidar.columns) == (16, 64)
    assert len(sc.changes) == 1


def test_teach_all_teaches_each_missing_teach_once(tmp_path: Path) -> None:
    d = tiny_scenario_dict()
    a = load_scenario(write_toml(d, tmp_path / "a.toml"))
    d["route"]["waypoints"] = [[-3.0, 0.0], [2.0, 0.0]]
    b = load_scenario(write_toml(d, tmp_path / "b.toml"))
    cache = tmp_path / "cache"
    assert teach_all([a, b, a], 2, cache) == 2  # two distinct teaches, on two processes
    assert cached_teach_dir(a, cache).is_dir() and cached_teach_dir(b, cache).is_dir()
    assert teach_all([a, b], 2, cache) == 0
    record, cached = load_or_teach(b, cache_dir=cache)
    assert cached and record.num_vertices >= 5


@pytest.mark.parametrize(("parent", "alive"), [("os.getppid()", True), ("1 << 30", False)])
def test_die_with_parent_checks_the_recorded_parent(parent: str, alive: bool) -> None:
    # A child whose recorded parent pid is not its parent (as after the parent died and the
    # child was re-parented) exits at once with status 1; with its real parent it lives on.
    code = f"import os; from sim.experiments.workers import die_with_parent as d; d({parent}); "
    code += "print('alive')"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert (res.returncode, "alive" in res.stdout) == ((0, True) if alive else (1, False))


# --------------------------------------------------------------------------- SIGKILL
def _session_processes(sid: int) -> list[tuple[int, str]]:
    """(pid, state) of the live (not zombie) processes whose session or process group is sid."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # exited meanwhile
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        state, pgrp, session = fields[0], int(fields[2]), int(fields[3])
        if sid in (pgrp, session) and state not in ("Z", "X"):
            out.append((int(entry.name), state))
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sweep_workers_exit_when_the_driver_is_killed(tmp_path: Path) -> None:
    toml = write_toml(tiny_scenario_dict(), tmp_path / "tiny.toml")
    out, cache = tmp_path / "out", tmp_path / "cache"
    cmd = [sys.executable, "-m", "sim.cli", "sweep", str(toml), "--seeds", "0:4",
           "--workers", "2", "--out", str(out), "--cache-dir", str(cache), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    driver = subprocess.Popen(cmd, env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    folder = out / "episodes" / "tiny"
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not list(folder.glob("seed_*.json")):
            assert driver.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.1)
        others = [p for p, _ in _session_processes(driver.pid) if p != driver.pid]
        assert len(others) >= 2  # the two workers (and multiprocessing's resource tracker)
        os.kill(driver.pid, signal.SIGKILL)  # the driver only
        driver.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and _session_processes(driver.pid):
            time.sleep(0.1)
        assert _session_processes(driver.pid) == []
    finally:
        if driver.poll() is None:
            driver.kill()
        for pid, _ in _session_processes(driver.pid):  # only if the test failed: clean up
            os.kill(pid, signal.SIGKILL)
    done = {p.name for p in folder.glob("seed_*.json")}
    assert 1 <= len(done) < 4
    resumed = run_sweep([toml], range(4), out, workers=2, cache_dir=cache, progress=False)
    assert {f"seed_{j.seed}.json" for j in resumed.skipped} == done
    todo = {f"seed_{k}.json" for k in range(4)} - done
    assert {f"seed_{j.seed}.json" for j in resumed.ran} == todo
    assert resumed.failed == [] and resumed.aggregate["missing"] == []
    assert all(j.result_path(out).exists() for j in make_jobs([toml], range(4)))
