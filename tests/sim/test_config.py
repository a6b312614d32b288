"""Scenario validation: good files load, each malformed file gives a one-line error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sim.cli import main
from sim.commands.check import check_file
from sim.config import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
BAD = sorted((Path(__file__).parent / "bad_scenarios").glob("*.toml"))


def _expected(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: ")
    return first.removeprefix("# expect: ")


def test_there_are_at_least_ten_bad_files() -> None:
    assert len(BAD) >= 10


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_file_gives_one_line_error_naming_file_and_field(path: Path) -> None:
    with pytest.raises(ScenarioError) as exc:
        check_file(str(path))
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    expected = _expected(path)
    if expected.startswith("not valid"):
        assert expected in msg
    else:
        assert msg.split(": ")[1].startswith(expected), msg


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_check_exits_2_without_traceback(path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and str(path) in err


def test_check_subprocess_exit_code() -> None:
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "check", str(BAD[0])], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.startswith("error: ")


@pytest.mark.parametrize("name", ["flat_lot", "forest"])
def test_shipped_scenarios_check_ok(name: str, capsys: pytest.CaptureFixture) -> None:
    path = ROOT / "scenarios" / f"{name}.toml"
    assert main(["check", str(path)]) == 0
    assert capsys.readouterr().out.startswith("ok: ")


def test_shipped_scenarios_declare_the_changes() -> None:
    for name in ("flat_lot", "forest"):
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        kinds = [c.type for c in sc.changes]
        assert kinds.count("cone") == 3 and {"mannequin", "sign", "pedestrian"} <= set(kinds)
        dup = {o.type for o in sc.world.objects}
        assert {"cone", "mannequin", "sign"} <= dup
        # static duplicates sit 3-5 m off the path
        assert all(3.0 <= abs(o.along[1]) <= 5.0 for o in sc.world.objects if o.along)
        # on-path changes leave a side to pass within the 2.5 m corridor
        assert all(abs(c.along[1]) <= 2.0 for c in sc.changes if c.along and c.type == "cone")


def test_field_error_names_the_nested_field() -> None:
    data = {"name": "x", "route": {"waypoints": [[0, 0], [1, 0]]},
            "changes": [{"type": "cone", "position": [0, 0], "speed_mps": -1}]}
    with pytest.raises(ScenarioError, match=r"^f\.toml: changes\[0\]\.speed_mps: "):
        parse_scenario(data, "f.toml")


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(tmp_path / "nope.toml")
