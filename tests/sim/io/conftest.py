"""A short recorded repeat run of the tiny scenario, shared by the export tests."""

from __future__ import annotations

import pytest
from scenario_factories import tiny_scenario_dict

from sim.config import Scenario, parse_scenario


@pytest.fixture(scope="session")
def short_scenario() -> Scenario:
    """The tiny scenario, cut to 1.2 s of repeat (12 LiDAR frames)."""
    d = tiny_scenario_dict()
    d["repeat"] = {"timeout_s": 1.2}
    return parse_scenario(d, "<tiny-short>")


@pytest.fixture(scope="session")
def short_run(tmp_path_factory, short_scenario):
    """(run folder, metrics, frames seen by an observer) of one recorded short run."""
    from sim.io.scan_record import ScanRecorder
    from sim.loop.runner import run_episode

    class Tap:  # keeps what the loop handed to observers, to compare the file against
        def __init__(self):
            self.scans, self.truth, self.cmd = [], [], []

        def on_reset(self, session):
            self.reset_time = session.time

        def on_step(self, session, info):
            self.scans.append(session.last_scan)
            self.truth.append(session.truth.T_world_vehicle.copy())
            self.cmd.append(tuple(session.world.vehicle.command))

        def on_end(self, session, metrics):
            self.metrics = metrics

    out = tmp_path_factory.mktemp("run")
    cache = tmp_path_factory.mktemp("cache")
    tap = Tap()
    metrics = run_episode(short_scenario, out_dir=out, progress=False, frame_panels=False,
                          cache_dir=cache, observers=[ScanRecorder(out), tap])
    return out, metrics, tap, cache
