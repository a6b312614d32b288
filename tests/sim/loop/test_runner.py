import json
import subprocess
import sys

import pytest

from sim.config import ScenarioError
from sim.io.results import read_jsonl
from sim.loop.runner import EpisodeObserver, run_episode
from tests.sim.loop.conftest import Recorder, Terminated, small_scenario_dict


# ----------------------------------------------------------------- argument checks (issue 17.5)
@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"scenario": 42}, TypeError, r"scenario must be a Scenario, a mapping or a path.*int"),
    ({"seed": "1"}, TypeError, r"seed must be an int >= 0 or None, got str"),
    ({"seed": True}, TypeError, r"seed must be an int >= 0 or None, got bool"),
    ({"seed": 1.0}, TypeError, r"seed must be an int >= 0 or None, got float"),
    ({"seed": -1}, ValueError, r"seed must be an int >= 0, got -1"),
    ({"out_dir": 3}, TypeError, r"out_dir must be a path \(str or os.PathLike\) or None, got int"),
    ({"cache_dir": b"x"}, TypeError, r"cache_dir must be a path .* got bytes"),
    ({"teach": {}}, TypeError, r"teach must be a TeachRecord or None, got dict"),
    ({"observers": "abc"}, TypeError, r"observers must be a sequence of EpisodeObserver"),
    ({"observers": [object()]}, TypeError, r"observers\[0\] must be an EpisodeObserver"),
])
def test_run_episode_rejects_bad_arguments(kwargs, error, match, small_scenario):
    args = {"scenario": small_scenario, **kwargs}
    with pytest.raises(error, match=match):
        run_episode(args.pop("scenario"), progress=False, **args)


def test_run_episode_validates_mappings_and_paths(tmp_path):
    bad = dict(small_scenario_dict(), route={"waypoints": [[0.0, 0.0]]})
    with pytest.raises(ScenarioError, match=r"<mapping>.*route.waypoints"):
        run_episode(bad, progress=False)
    with pytest.raises(ScenarioError, match="cannot read file"):
        run_episode(str(tmp_path / "missing.toml"), progress=False)
    with pytest.raises(ScenarioError, match="cannot read file"):
        run_episode(tmp_path / "missing.toml", progress=False)


# ----------------------------------------------------------------- observers
def test_terminated_run_writes_partial_files_and_reraises(small_scenario, teach_cache, tmp_path):
    rec = Recorder(stop_at=10)
    assert isinstance(rec, EpisodeObserver)
    with pytest.raises(Terminated):
        run_episode(small_scenario, out_dir=tmp_path, progress=False, cache_dir=teach_cache,
                    observers=[rec])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["complete"] is False and m["end_reason"] == "terminated" and m["frames"] == 10
    assert len(read_jsonl(tmp_path / "frames.jsonl")) == 10
    assert rec.calls[-1] == "end" and rec.ended is not None
    assert rec.ended["end_reason"] == "terminated" and rec.ended["complete"] is False
    assert not (tmp_path / "trajectory.png").exists()  # figures only for complete runs


# ----------------------------------------------------------------- package entry points
def test_import_sim_stays_light_and_exposes_the_entry_points():
    code = ("import sys, sim; assert 'mujoco' not in sys.modules, 'mujoco imported';"
            "from sim.config import load_scenario; assert sim.load_scenario is load_scenario;"
            "assert 'mujoco' not in sys.modules and set(sim.__all__) <= set(dir(sim))")
    subprocess.run([sys.executable, "-c", code], check=True)
    import sim
    from sim.envs.repeat import RepeatEnv
    from sim.loop.session import RepeatSession

    assert sim.run_episode is run_episode and sim.RepeatSession is RepeatSession
    assert sim.RepeatEnv is RepeatEnv

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = sim.nope
