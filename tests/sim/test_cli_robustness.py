"""Signals, bad paths, locked output folders and failed writes, with real processes and signals.

A command is stalled at a chosen point by a wrapper run in the child (``STALL_TARGET``: the
wrapped callable blocks after ``STALL_AFTER`` calls and touches ``STALL_MARKER``), so a signal
always arrives mid-work, whatever the machine's load. The tiny scenario is taught once per
module into a shared cache.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from scenario_factories import tiny_scenario_dict, write_tiny_scenario

from sim.cli import main
from sim.config import Scenario, load_scenario
from sim.io import results
from sim.io.outdir import locked_dir
from sim.io.results import read_jsonl

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


BOOT = r"""
import importlib, os, sys, time
target = os.environ.get("STALL_TARGET")
if target:
    module, _, attrs = target.partition(":")
    owner = importlib.import_module(module)
    *path, name = attrs.split(".")
    for p in path:
        owner = getattr(owner, p)
    original = getattr(owner, name)
    calls = [0]
    def stalled(*args, **kwargs):
        calls[0] += 1
        if calls[0] > int(os.environ["STALL_AFTER"]):
            open(os.environ["STALL_MARKER"], "w").close()
            while True:
                time.sleep(0.02)
        return original(*args, **kwargs)
    setattr(owner, name, stalled)
from sim.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def tiny_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = write_tiny_scenario(tmp_path_factory.mktemp("scenario") / "tiny.toml")
    assert load_scenario(path) == Scenario.model_validate(tiny_scenario_dict())
    return path


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory, tiny_toml: Path) -> Path:
    """A teach cache holding the tiny scenario's teach (taught once for the module)."""
    from sim.teach.cache import load_or_teach

    folder = tmp_path_factory.mktemp("cache")
    load_or_teach(load_scenario(tiny_toml), cache_dir=folder)
    return folder


def _env(**extra: str) -> dict[str, str]:
    path = os.pathsep.join([str(ROOT), str(ROOT / "tests"), str(HERE), *sys.path])
    return {**os.environ, "PYTHONPATH": path, **extra}


def _start(args: list[Any], tmp: Path, stall: str | None = None, after: int = 0,
           **env: str) -> tuple[subprocess.Popen[str], Path]:
    """Start ``lasersam ARGS`` in a child process; ``stall`` blocks that callable there."""
    marker = tmp / "stalled"
    extra = dict(env)
    if stall:
        extra |= {"STALL_TARGET": stall, "STALL_AFTER": str(after), "STALL_MARKER": str(marker)}
    proc = subprocess.Popen([sys.executable, "-c", BOOT, *map(str, args)], cwd=tmp,
                            env=_env(**extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return proc, marker


def _wait_for(path: Path, proc: subprocess.Popen[str], timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"exited {proc.returncode} before {path.name}:\n{out}\n{err}")
        assert time.monotonic() < deadline, f"no {path} after {timeout} s"
        time.sleep(0.02)


def _stop(proc: subprocess.Popen[str], signum: int) -> tuple[str, str]:
    proc.send_signal(signum)
    return proc.communicate(timeout=60)


def _one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return lines[-1]


def _is_gone(pid: int, timeout: float = 10.0) -> bool:
    """Whether process ``pid`` has exited (a zombie counts as exited)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except (FileNotFoundError, ProcessLookupError):
            return True
        if "\nState:\tZ" in status:
            return True
        time.sleep(0.05)
    return False


def _run_args(toml: Path, out: Path, cache: Path) -> list[Any]:
    return ["run", toml, "--out", out, "--no-progress", "--no-panels", "--cache-dir", cache]


# ----------------------------------------------------------------- 17.2 signals
HANDLER_CHILD = """
import os, signal, time
from sim.signals import Terminated, handle_termination

before = signal.getsignal(signal.SIGTERM)
try:
    with handle_termination():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # interrupted by the handler
        finally:
            os.kill(os.getpid(), signal.SIGHUP)  # a second signal during clean-up: ignored
            time.sleep(0.05)
except Terminated as exc:
    assert isinstance(exc, KeyboardInterrupt)
    assert (exc.signum, exc.exit_code, exc.end_reason) == (signal.SIGTERM, 143, "terminated")
    assert str(exc) == "terminated by SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before
    assert Terminated(signal.SIGHUP).exit_code == 129
    print("ok")
"""


def test_handle_termination_raises_once_and_restores_handlers() -> None:
    # in a child process of its own: the signals go to that process's main thread (a test
    # worker of pytest-xdist may run tests off its main thread)
    out = subprocess.run([sys.executable, "-c", HANDLER_CHILD], capture_output=True, text=True,
                         timeout=60)
    assert (out.returncode, out.stdout.strip()) == (0, "ok"), out.stderr


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_run_stopped_by_signal_leaves_terminated_partial_results(
    tmp_path: Path, tiny_toml: Path, cache: Path, signum: int, code: int
) -> None:
    out = tmp_path / "out"
    proc, marker = _start(_run_args(tiny_toml, out, cache), tmp_path,
                          stall="sim.loop.session:RepeatSession.step", after=3)
    _wait_for(marker, proc)
    _, err = _stop(proc, signum)
    assert proc.returncode == code, err
    assert _one_line(err) == f"terminated by {signal.Signals(signum).name}"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["end_reason"] == "terminated"
    assert len(read_jsonl(out / "frames.jsonl")) == 3  # the three frames stepped before
    assert json.loads((out / "config.json").read_text())["name"] == "tiny"
    with locked_dir(out, "--out"):  # the dead run's lock is gone with it
        pass


def test_teach_stopped_by_sigterm_writes_no_record(tmp_path: Path, tiny_toml: Path) -> None:
    out = tmp_path / "teach"
    proc, marker = _start(["teach", tiny_toml, "--out", out, "--no-progress"], tmp_path,
                          stall="sim.teach.drive:run_teach")
    _wait_for(marker, proc)
    _, err = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 143, err
    assert _one_line(err) == "terminated by SIGTERM"
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # no half record


def test_eval_stopped_by_sigterm_exits_143(tmp_path: Path, tiny_toml: Path, cache: Path) -> None:
    out = tmp_path / "eval"
    args = ["eval", tiny_toml, "--out", out, "--frames-per-scenario", "3", "--no-progress",
            "--cache-dir", cache, "--teach-workers", "1"]
    proc, marker = _start(args, tmp_path, after=1,
                          stall="sim.experiments.table1:ScenarioEvaluator.run_frame")
    _wait_for(marker, proc)
    _, err = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 143, err
    assert _one_line(err) == "terminated by SIGTERM"
    assert not (out / "table.json").exists()


def stalling_episode(scenario: Scenario, *, seed: int | None, **_: Any) -> dict[str, Any]:
    """Sweep episode: seeds 0 and 1 finish at once; seed 2 records its pid and never ends."""
    if seed == 2:
        Path(os.environ["STALL_PID_FILE"]).write_text(str(os.getpid()))
        while True:
            time.sleep(0.02)
    return {"scenario": scenario.name, "seed": seed, "success": True, "complete": True}


def test_sweep_stopped_by_sigterm_keeps_finished_episodes_and_stops_workers(
    tmp_path: Path, tiny_toml: Path
) -> None:
    out = tmp_path / "sweep"
    pid_file = tmp_path / "worker.pid"
    args = ["sweep", tiny_toml, "--seeds", "0:4", "--workers", "1", "--out", out,
            "--no-progress", "--episode-fn", "test_cli_robustness:stalling_episode"]
    proc, _ = _start(args, tmp_path, STALL_PID_FILE=str(pid_file))
    _wait_for(pid_file, proc)
    _wait_for(out / "episodes" / "tiny" / "seed_1.json", proc)  # the driver has it saved
    _, err = _stop(proc, signal.SIGTERM)
    assert proc.returncode == 143, err
    assert _one_line(err).startswith("terminated by SIGTERM: finished episodes are saved")
    done = sorted((out / "episodes" / "tiny").glob("seed_*.json"))
    assert [p.name for p in done] == ["seed_0.json", "seed_1.json"]
    assert [json.loads(p.read_text())["seed"] for p in done] == [0, 1]
    assert _is_gone(int(pid_file.read_text())), "the sweep left its worker running"


# ----------------------------------------------------------------- 17.3 paths
@pytest.mark.parametrize("which", ["out_in_proc", "cache_is_file"])
def test_bad_folder_is_one_line_exit_2_in_a_real_process(
    tmp_path: Path, tiny_toml: Path, cache: Path, which: str
) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    out, cache_dir = (Path("/proc/nope"), cache) if which == "out_in_proc" else \
        (tmp_path / "out", afile)
    proc = subprocess.run([sys.executable, "-m", "sim.cli", *map(str, _run_args(
        tiny_toml, out, cache_dir))], cwd=tmp_path, env=_env(), capture_output=True, text=True,
        timeout=120)
    assert proc.returncode == 2, proc.stderr
    flag, path = ("--out", out) if which == "out_in_proc" else ("--cache-dir", afile)
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]  # exactly one line
    assert proc.stderr.startswith(f"error: {flag} {path}: ")
    assert "lasersam run:" not in proc.stdout  # refused before the run started


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["run", "{toml}", "--out", "{file}/sub", "--cache-dir", "{cache}"],
         "error: --out {file}/sub: a parent of it is a file, not a folder"),
        (["teach", "{toml}", "--out", "{file}"], "error: --out {file}: exists and is not a folder"),
        (["eval", "{toml}", "--out", "/proc/nope", "--cache-dir", "{cache}"],
         "error: --out /proc/nope: cannot create the folder (No such file or directory)"),
        (["sweep", "{toml}", "--seeds", "0:2", "--cache-dir", "{file}"],
         "error: --cache-dir {file}: exists and is not a folder"),
    ],
)
def test_bad_folder_of_each_command(tmp_path: Path, tiny_toml: Path, cache: Path, capsys,
                                    monkeypatch: pytest.MonkeyPatch, argv: list[str],
                                    expect: str) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["lasersam"])
    afile = tmp_path / "afile"
    afile.write_text("x")
    subs = {"toml": tiny_toml, "file": afile, "cache": cache}
    assert main([a.format(**subs) for a in argv]) == 2
    assert capsys.readouterr().err == expect.format(**subs) + "\n"


def test_missing_parents_are_created(tmp_path: Path) -> None:
    from sim.io.outdir import prepare_dir

    assert prepare_dir(tmp_path / "a" / "b" / "c", "--out") == tmp_path / "a" / "b" / "c"
    assert (tmp_path / "a" / "b" / "c").is_dir()


def test_full_disk_refused_before_work(tmp_path: Path, tiny_toml: Path, cache: Path, capsys,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    from sim.io import outdir

    real = shutil.disk_usage

    def nearly_full(path: Any) -> Any:  # 10 MiB free, whatever the disk
        u = real(path)
        return type(u)(u.total, u.total - 10 * 2**20, 10 * 2**20)

    monkeypatch.setattr(outdir.shutil, "disk_usage", nearly_full)
    monkeypatch.setattr(sys, "argv", ["lasersam"])
    out = tmp_path / "out"
    assert main([str(a) for a in _run_args(tiny_toml, out, cache)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: --cache-dir {cache}: only 10 MiB free on its disk, 50 MiB needed\n"
    assert not out.exists()


def _error_line(err: str) -> str:
    """The one error line of a command's stderr: its last, after one line per warning kind.

    Warnings are counted by kind and printed once each when the command ends, before the error
    (:mod:`sim.logs`); the tiny scenario's scan leaves directions unconstrained, so it warns.
    """
    lines = err.splitlines()
    warnings = lines[:-1]
    assert all(w.startswith("warning: ") for w in warnings), err
    assert len(set(warnings)) == len(warnings), err  # each kind once
    return lines[-1]


def test_disk_full_mid_run_ends_with_one_line_and_readable_files(
    tmp_path: Path, tiny_toml: Path, cache: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_write = results.JsonlWriter.write

    def write_until_full(self: results.JsonlWriter, record: dict[str, Any]) -> None:
        if self.count == 5:  # the disk fills after 5 frames
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
        real_write(self, record)

    monkeypatch.setattr(results.JsonlWriter, "write", write_until_full)
    monkeypatch.setattr(sys, "argv", ["lasersam"])
    out = tmp_path / "out"
    assert main([str(a) for a in _run_args(tiny_toml, out, cache)]) == 1
    err = capsys.readouterr().err
    assert _error_line(err) == f"error: {out / 'frames.jsonl'}: No space left on device (ENOSPC)"
    assert len(read_jsonl(out / "frames.jsonl")) == 5
    assert json.loads((out / "config.json").read_text())["name"] == "tiny"
    assert sorted(p.name for p in out.iterdir()) == [".lock", "config.json", "frames.jsonl"]


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (Linux)")
def test_real_enospc_from_dev_full_is_one_line(tmp_path: Path, tiny_toml: Path, cache: Path,
                                               capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "frames.jsonl").symlink_to("/dev/full")  # every write there fails with ENOSPC
    monkeypatch.setattr(sys, "argv", ["lasersam"])
    assert main([str(a) for a in _run_args(tiny_toml, out, cache)]) == 1
    err = capsys.readouterr().err
    assert _error_line(err) == f"error: {out / 'frames.jsonl'}: No space left on device (ENOSPC)"
    assert json.loads((out / "config.json").read_text())["name"] == "tiny"


class _HalfThenFull:
    """A file that takes half of the next write, then reports a full disk (unit-test fake)."""

    def __init__(self, f: Any) -> None:
        self.f = f

    def write(self, data: memoryview) -> int:
        self.f.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.f, name)


def test_jsonl_writer_cuts_a_partial_line_after_a_failed_write(tmp_path: Path) -> None:
    path = tmp_path / "frames.jsonl"
    w = results.JsonlWriter(path)
    w.write({"i": 0})
    w.write({"i": 1})
    w._f = _HalfThenFull(w._f)
    with pytest.raises(OSError) as info:
        w.write({"i": 2, "pad": "x" * 100})
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(path)
    w.close()
    assert path.read_text() == '{"i":0}\n{"i":1}\n'
    assert w.count == 2


# ----------------------------------------------------------------- 17.4 one writer per folder
def test_second_run_on_one_out_refuses(tmp_path: Path, tiny_toml: Path, cache: Path) -> None:
    out = tmp_path / "out"
    first, marker = _start(_run_args(tiny_toml, out, cache), tmp_path,
                           stall="sim.loop.session:RepeatSession.step", after=3)
    _wait_for(marker, first)
    second = subprocess.run([sys.executable, "-m", "sim.cli",
                             *map(str, _run_args(tiny_toml, out, cache))], cwd=tmp_path,
                            env=_env(), capture_output=True, text=True, timeout=120)
    assert second.returncode == 2, second.stderr
    line = _one_line(second.stderr)
    assert second.stderr.strip() == line
    assert line == (f"error: --out {out} is in use by another process (pid {first.pid}) "
                    f"(lock {out / '.lock'} held); wait for it to finish or choose another "
                    "folder")
    assert len(read_jsonl(out / "frames.jsonl")) == 3  # the first run's file, untouched
    _, err = _stop(first, signal.SIGTERM)
    assert first.returncode == 143, err


@pytest.mark.parametrize("command", ["teach", "eval", "sweep"])
def test_locked_out_refused_by_each_command(tmp_path: Path, tiny_toml: Path, cache: Path,
                                            capsys, monkeypatch: pytest.MonkeyPatch,
                                            command: str) -> None:
    monkeypatch.setattr(sys, "argv", ["lasersam"])
    out = tmp_path / "out"
    extra = {"teach": [], "eval": ["--cache-dir", str(cache)],
             "sweep": ["--seeds", "0:2", "--cache-dir", str(cache)]}[command]
    with locked_dir(out, "--out"):  # held by this process through another open file
        assert main([command, str(tiny_toml), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --out {out} is in use by another process (pid {os.getpid()})")
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing was written
